"""Pictures for humans: flow colour wheel, label overlays, depth colour maps, side-by-side panels."""
