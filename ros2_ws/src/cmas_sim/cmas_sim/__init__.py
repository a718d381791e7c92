"""cmas_sim."""
