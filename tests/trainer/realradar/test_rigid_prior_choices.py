"""``visc train real --rigid-prior`` takes every rigid motion the model knows."""

from __future__ import annotations

import pytest

from radarflow.model.config import RIGID_PRIORS
from trainer.realradar import FinetuneConfig


@pytest.mark.parametrize("prior", RIGID_PRIORS)
def test_the_finetune_configuration_accepts_every_rigid_prior(prior: str) -> None:
    config = FinetuneConfig(init="i", data="d", val="v", out="o", rigid_prior=prior)
    assert config.rigid_prior == prior
