"""The P&D gain certificate's parts (groundstation/analysis/stability.py puts them together)."""
