"""The phased trainer and its loss terms."""
