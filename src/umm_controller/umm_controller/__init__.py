"""umm_controller."""
