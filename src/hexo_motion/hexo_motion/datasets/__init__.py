"""Readers for the shared real gait data sets (not part of the core: the core never reads files)."""
