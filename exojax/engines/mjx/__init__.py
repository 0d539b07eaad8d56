"""engines/mjx."""
