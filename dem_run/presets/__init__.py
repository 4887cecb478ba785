"""Embedded scene presets (TOML): ``paper``, ``default``, ``test``."""
