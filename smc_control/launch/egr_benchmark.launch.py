"""Placeholder: replaced by the runtime work (issue 3)."""
