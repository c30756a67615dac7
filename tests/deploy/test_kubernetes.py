"""Every Kubernetes manifest parses into the Kubernetes API models, exactly, and hangs together.

Each object is deserialised into the ``kubernetes`` client's model of its apiVersion and kind and
serialised back; the two must be equal, so a misspelt field (which the models drop), a missing
required one (which they refuse) or a value of the wrong type (which they convert) fails. The
typo tests prove that on mutated copies.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any

import pytest
from kubernetes.client import ApiClient

from tests.deploy.deployfiles import K8S, k8s_documents, pod_specs

API = ApiClient()
HEALTH_PATHS = {
    "livenessProbe": "/healthz",
    "readinessProbe": "/readyz",
    "startupProbe": "/healthz",
}


def model_name(doc: dict[str, Any]) -> str:
    """``apps/v1`` + ``Deployment`` -> ``V1Deployment``: the client's class for the object."""
    return doc["apiVersion"].split("/")[-1].capitalize() + doc["kind"]


def round_trip(doc: dict[str, Any]) -> Any:
    """The object through its API model and back (raises ValueError on a missing field)."""
    model = API._ApiClient__deserialize(doc, model_name(doc))  # type: ignore[attr-defined]
    return API.sanitize_for_serialization(model)


def assert_valid(doc: dict[str, Any]) -> None:
    back = round_trip(doc)
    assert back == doc, f"{doc['kind']} {doc['metadata']['name']}: fields the API does not know"


DOCS = list(k8s_documents())


@pytest.mark.parametrize(
    "doc",
    [d for _p, d in DOCS],
    ids=[f"{p.name}:{d['kind']}:{d['metadata']['name']}" for p, d in DOCS],
)
def test_each_manifest_is_exactly_its_kubernetes_api_model(doc: dict[str, Any]) -> None:
    assert_valid(doc)


def test_the_manifests_hold_every_workload_the_backend_needs() -> None:
    kinds = {(d["kind"], d["metadata"]["name"]) for _p, d in DOCS}
    assert {
        ("StatefulSet", "router"),
        ("Service", "router"),
        ("Deployment", "ingest"),
        ("Deployment", "model-server"),
        ("Deployment", "labeler"),
        ("HorizontalPodAutoscaler", "labeler"),
        ("CronJob", "trainer"),
        ("ConfigMap", "visc-backend"),
    } <= kinds
    assert all(d["metadata"].get("namespace", "visc") == "visc" for _p, d in DOCS)


def _deployment(name: str) -> dict[str, Any]:
    return next(d for _p, d in DOCS if d["kind"] == "Deployment" and d["metadata"]["name"] == name)


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d["spec"].update(replcas=d["spec"].pop("replicas")),
        lambda d: d["spec"]["template"]["spec"]["containers"][0].update(imagePullPolcy="Always"),
        lambda d: d["spec"]["template"]["spec"]["containers"][0]["readinessProbe"].update(
            httpGet={"path": "/readyz", "prot": "metrics"}
        ),
        lambda d: d["spec"]["template"]["spec"]["containers"][0]["env"][0].update(value=9464),
        lambda d: d["spec"]["template"]["spec"]["containers"][0].pop("name"),
    ],
    ids=[
        "misspelt-field",
        "misspelt-container-field",
        "misspelt-probe-field",
        "int-env",
        "no-name",
    ],
)
def test_an_injected_typo_fails(mutate: Any) -> None:
    doc = copy.deepcopy(_deployment("ingest"))
    assert_valid(doc)
    mutate(doc)
    with pytest.raises((AssertionError, ValueError)):
        assert_valid(doc)


@pytest.mark.parametrize("workload", [name for name, _s in pod_specs()])
def test_http_probes_use_healthz_for_liveness_and_readyz_for_readiness(workload: str) -> None:
    spec = dict(pod_specs())[workload]
    for container in spec["containers"]:
        ports = {p["name"]: p["containerPort"] for p in container.get("ports", [])}
        for probe_kind, path in HEALTH_PATHS.items():
            probe = container.get(probe_kind)
            if probe is None:
                continue
            check = probe.get("httpGet") or probe.get("tcpSocket")
            assert check is not None, (workload, probe_kind)
            assert check["port"] in ports, (workload, probe_kind, "names no declared port")
            if "httpGet" in probe:
                assert probe["httpGet"]["path"] == path, (workload, probe_kind)
        if workload not in ("router", "trainer"):  # the router is TCP; the trainer a batch job
            assert container["livenessProbe"]["httpGet"]["path"] == "/healthz"
            assert container["readinessProbe"]["httpGet"]["path"] == "/readyz"


def test_services_select_a_workload_and_name_its_ports() -> None:
    pods = {}
    for _p, d in DOCS:
        if d["kind"] in ("Deployment", "StatefulSet"):
            template = d["spec"]["template"]
            ports = {p["name"] for c in template["spec"]["containers"] for p in c.get("ports", [])}
            pods[d["metadata"]["name"]] = (template["metadata"]["labels"], ports)
    for _p, d in DOCS:
        if d["kind"] != "Service":
            continue
        selector = d["spec"]["selector"]
        matches = [
            ports
            for labels, ports in pods.values()
            if all(labels.get(k) == v for k, v in selector.items())
        ]
        assert matches, f"service {d['metadata']['name']} selects no workload"
        for port in d["spec"]["ports"]:
            assert port["targetPort"] in matches[0], (d["metadata"]["name"], port)


def _created_secrets() -> dict[str, set[str]]:
    """Secret name -> its keys, as deploy/k8s/create-secrets.sh makes them."""
    script = (K8S / "create-secrets.sh").read_text().replace("\\\n", " ")
    secrets: dict[str, set[str]] = {}
    for line in re.findall(r"^apply (.+)$", script, re.M):
        name, *args = line.split()
        secrets[name] = {m.group(1) for a in args if (m := re.match(r"--from-file=([^=]+)=", a))}
    return secrets


def test_every_secret_and_config_map_a_pod_uses_is_made() -> None:
    secrets = _created_secrets()
    config_maps = {d["metadata"]["name"] for _p, d in DOCS if d["kind"] == "ConfigMap"}
    claims = {d["metadata"]["name"] for _p, d in DOCS if d["kind"] == "PersistentVolumeClaim"}
    for workload, spec in pod_specs():
        for volume in spec.get("volumes", []):
            if "secret" in volume:
                name = volume["secret"]["secretName"]
                assert name in secrets, (workload, name)
                for item in volume["secret"].get("items", []):
                    assert item["key"] in secrets[name], (workload, name, item["key"])
            if "persistentVolumeClaim" in volume:
                assert volume["persistentVolumeClaim"]["claimName"] in claims, workload
        for container in spec["containers"]:
            for source in container.get("envFrom", []):
                assert source["configMapRef"]["name"] in config_maps, workload
            mounted = {m["name"] for m in container.get("volumeMounts", [])}
            assert mounted <= {v["name"] for v in spec.get("volumes", [])}, workload


def test_the_labeler_scales_on_the_workers_queue_depth_metric() -> None:
    hpa = next(d for _p, d in DOCS if d["kind"] == "HorizontalPodAutoscaler")
    assert hpa["spec"]["scaleTargetRef"] == {
        "apiVersion": "apps/v1",
        "kind": "Deployment",
        "name": "labeler",
    }
    (metric,) = hpa["spec"]["metrics"]
    assert metric["external"]["metric"]["name"] == "visc_labeler_queue_jobs"
    assert metric["external"]["metric"]["selector"]["matchLabels"] == {"state": "queued"}
    worker_metrics = Path(__file__).parents[2] / "labeler" / "worker" / "metrics.py"
    if worker_metrics.exists():  # the name the worker exports (labeler/worker/metrics.py)
        assert '"visc_labeler_queue_jobs"' in worker_metrics.read_text()


def test_every_container_runs_the_one_image_the_kustomization_sets() -> None:
    import yaml

    kustomization = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    (image,) = kustomization["images"]
    listed = {Path(r).name for r in kustomization["resources"]}
    assert listed == {p.name for p, _d in DOCS}
    for workload, spec in pod_specs():
        for container in spec["containers"]:
            assert container["image"].split(":")[0] == image["name"], workload
