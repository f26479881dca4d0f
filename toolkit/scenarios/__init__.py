"""Named scenarios shipped with the package (TOML package data)."""
