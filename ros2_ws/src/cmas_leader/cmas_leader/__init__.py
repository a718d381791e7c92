"""cmas_leader."""
