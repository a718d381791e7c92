"""cmas_follower."""
