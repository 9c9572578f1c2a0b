"""umm_sim."""
