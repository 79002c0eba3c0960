"""From trajectory to mission: items, builders per firmware, and the files tools read."""
