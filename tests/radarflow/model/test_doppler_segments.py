"""``ModelConfig.doppler_segments``: under the checked priors the Doppler alone segments."""

from __future__ import annotations

import dataclasses

import torch

from radarflow.model import ModelConfig, build_model, plain_inference, refined_inference
from tests.radarflow.model.test_checked_prior import DT, TINY, _turning_pair


def _static(threshold: float, doppler_segments: bool) -> torch.Tensor:
    """frame 1's static points of the turning pair under ``checked-radial``, one seed's weights."""
    pc1, pc2, _ = _turning_pair(7)
    config = dataclasses.replace(
        TINY,
        static_threshold=threshold,
        rigid_prior="checked-radial",
        doppler_segments=doppler_segments,
    )
    torch.manual_seed(0)
    model = build_model(config).eval()
    with torch.no_grad():
        out = model(torch.from_numpy(pc1)[None], torch.from_numpy(pc2)[None], interval=DT)
    return out.is_static[0]


def test_the_doppler_alone_segments_whatever_the_static_head_says() -> None:
    movers = torch.zeros(80, dtype=torch.bool)
    movers[:10] = True  # the fixture's receding points
    for threshold in (0.001, 0.999):  # the head calls every point static, then none
        assert torch.equal(_static(threshold, doppler_segments=True), ~movers)
    # Off, a head that calls a mover static overrules the Doppler: every point static.
    assert _static(0.001, doppler_segments=False).all()
    assert torch.equal(_static(0.999, doppler_segments=False), ~movers)


def test_refined_sets_it_and_earlier_manifests_keep_their_meaning() -> None:
    refined = refined_inference(ModelConfig())
    assert refined.doppler_segments
    assert refined.to_dict()["doppler_segments"] is True
    assert ModelConfig.from_dict(refined.to_dict()) == refined
    assert not plain_inference(refined).doppler_segments
    assert "doppler_segments" not in ModelConfig().to_dict()  # legacy bytes
    # A refined manifest written before the field reads as the OR it ran with.
    earlier = {k: v for k, v in refined.to_dict().items() if k != "doppler_segments"}
    assert not ModelConfig.from_dict(earlier).doppler_segments
