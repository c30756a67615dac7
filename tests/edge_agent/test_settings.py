"""Edge settings: a bad value is a ConfigError naming the setting, like every bad setting."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge_agent.settings import EdgeAgentSettings
from shared.config import load_settings
from shared.errors import ConfigError


@pytest.mark.parametrize("field", ["vehicle", "model_name"])
def test_a_malformed_id_in_the_settings_is_a_config_error(tmp_path: Path, field: str) -> None:
    config = tmp_path / "visc.toml"
    config.write_text(f'[edge]\n{field} = "../../etc"\n')

    with pytest.raises(ConfigError, match=field) as caught:
        load_settings(EdgeAgentSettings, config)

    assert caught.value.exit_code == 2


def test_a_valid_vehicle_id_loads(tmp_path: Path) -> None:
    config = tmp_path / "visc.toml"
    config.write_text('[edge]\nvehicle = "car-007"\n')

    assert load_settings(EdgeAgentSettings, config).edge.vehicle == "car-007"
