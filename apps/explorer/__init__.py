"""viser preference explorer."""
