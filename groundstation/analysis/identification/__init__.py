"""`groundstation identify`'s parts (groundstation/analysis/identify.py puts them together)."""
