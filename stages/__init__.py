"""Stage modules: one per stage, each exposing STAGE (registered as an entry point)."""
