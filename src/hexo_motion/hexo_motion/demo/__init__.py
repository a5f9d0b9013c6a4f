"""The closed-loop demo (README command one) and the process plumbing its integration tests share."""
