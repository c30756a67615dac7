"""The named inference settings: plain, refined, and the names of configs."""

from __future__ import annotations

import pytest

from radarflow.model import (
    INFERENCES,
    ModelConfig,
    ModelConfigError,
    inference_name,
    plain_inference,
    refined_inference,
    with_inference,
)


def test_plain_is_the_legacy_config_and_writes_no_added_field() -> None:
    refined = refined_inference(ModelConfig(hidden=16))
    plain = plain_inference(refined)
    assert plain == ModelConfig(hidden=16)
    assert plain.to_dict() == ModelConfig(hidden=16).to_dict()
    assert "rigid_prior" not in plain.to_dict()


def test_each_name_gives_its_setting_and_is_named_back() -> None:
    for name in INFERENCES:
        config = with_inference(ModelConfig(), name)
        assert inference_name(config) == name
        assert ModelConfig.from_dict(config.to_dict()) == config  # the manifest round trip
    assert with_inference(ModelConfig(), "refined") == refined_inference(ModelConfig())
    assert inference_name(ModelConfig(rigid_prior="checked")) == "custom"
    # A setting changes inference only: the architecture stays.
    assert plain_inference(refined_inference(ModelConfig(feat_dim=32))).feat_dim == 32


def test_an_unknown_name_is_refused() -> None:
    with pytest.raises(ModelConfigError, match="'fancy' is not one of"):
        with_inference(ModelConfig(), "fancy")
