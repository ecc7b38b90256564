"""Dataset layout, scene cards, loading and conversion."""
