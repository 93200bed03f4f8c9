"""Bundled manifests (package data)."""
