"""umm_dynamics."""
