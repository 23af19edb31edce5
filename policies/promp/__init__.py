"""ProMP: the same basis representation with a time-indexed phase (the BIP baseline)."""
