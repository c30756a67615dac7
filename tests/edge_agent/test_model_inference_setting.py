"""The vehicle runs a model under the inference setting its manifest carries (issue 17): a run
trained at ``visc train flow``'s default (refined) is refined on the vehicle too, an old plain
manifest stays plain, and the vehicle's local-training copy trains the plain network's steps."""

from __future__ import annotations

import torch
from safetensors.torch import save as save_tensors

from edge_agent.model_runtime import load_network
from radarflow.model import (
    ModelConfig,
    RadarFlowNet,
    build_model,
    inference_name,
    plain_inference,
    refined_inference,
)
from shared.ids import sha256_bytes
from shared.releases import ModelManifest, WeightsInfo
from tests.radarflow.model.scenes import make_scene
from trainer.training import model_config_for


def _manifest(config: ModelConfig, weights: bytes) -> ModelManifest:
    info = WeightsInfo(sha256=sha256_bytes(weights), size=len(weights))
    return ModelManifest("radarflow", "v1", info, config.to_dict())


def _flow(network: RadarFlowNet, scene_seed: int = 0) -> torch.Tensor:
    scene = make_scene(batch=2, seed=scene_seed)
    with torch.no_grad():
        return network(scene.pc1, scene.pc2, interval=torch.full((2,), scene.dt)).flow


def test_the_vehicle_runs_the_setting_its_manifest_carries() -> None:
    torch.manual_seed(0)
    trained = build_model(model_config_for())  # as visc train flow builds a new run's model
    weights = save_tensors({k: v.contiguous() for k, v in trained.state_dict().items()})
    on_board = load_network(_manifest(trained.config, weights), weights).network
    assert on_board.config == refined_inference(ModelConfig())
    assert inference_name(on_board.config) == "refined"
    assert torch.equal(_flow(on_board), _flow(trained.eval()))
    # The same weights under an old (plain) manifest run plain, and flow differently.
    plain = load_network(_manifest(plain_inference(trained.config), weights), weights).network
    assert inference_name(plain.config) == "plain"
    assert not torch.allclose(_flow(plain), _flow(on_board))


def test_a_refined_models_training_steps_are_the_plain_networks() -> None:
    torch.manual_seed(1)
    refined = build_model(model_config_for("refined")).train()
    plain = build_model(model_config_for("plain")).train()
    plain.load_state_dict(refined.state_dict())
    # In training mode (local training on the vehicle, federated rounds) neither the prior nor
    # the refinement runs: the same forward pass, so the same gradients.
    assert torch.equal(_flow(refined, 3), _flow(plain, 3))
