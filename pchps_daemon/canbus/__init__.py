"""pchps."""
