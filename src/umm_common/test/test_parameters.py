"""The managed nodes' own parameters through ParameterTable.validate (one validation path)."""
import pytest

from umm_common.config import ConfigError
from umm_common.parameters import Param, ParameterTable

TABLE = ParameterTable("demo_node", Param("gain", "a gain", 1.0, min=0.0))


@pytest.mark.parametrize("value", [120, -1, 2.5, True, "high"])
def test_a_bad_realtime_priority_names_the_file_and_field(value):
    with pytest.raises(ConfigError) as exc:
        TABLE.validate({"gain": 2.0, "realtime_priority": value}, "demo.yaml")
    assert exc.value.file == "demo.yaml" and "realtime_priority" in exc.value.field
    assert "0 (normal scheduling) to 99" in exc.value.message


def test_realtime_priority_and_autostart_pass_through():
    out = TABLE.validate({"gain": 2.0, "realtime_priority": 50, "autostart": False}, "demo.yaml")
    assert out["realtime_priority"] == 50 and out["autostart"] is False and out["gain"] == 2.0
    assert "realtime_priority" not in TABLE.validate({"gain": 2.0}, "demo.yaml")
