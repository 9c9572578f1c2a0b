"""umm_observer."""
