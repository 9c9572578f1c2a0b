"""umm_scenario: what one experiment run is (docs/scenarios.md).

    from umm_scenario import load_scenario
    sc = load_scenario("config/scenarios/paper_circle.yaml")
"""
from .scenario import Event, Payload, Scenario, Sensors, load_scenario

__all__ = ["Event", "Payload", "Scenario", "Sensors", "load_scenario"]
