"""umm_bringup."""
