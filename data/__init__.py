"""Packaged parameter sets (TOML) and golden data; see README in this folder."""
