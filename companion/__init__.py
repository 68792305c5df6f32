"""The follow-me companion application and the `statrack` CLI."""
