"""The supervision extractor's settings (one frozen pydantic model, hashed into each shard)."""

from __future__ import annotations

import hashlib
import json
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

LABELER_VERSION = "v3"
"""The labels' version (a shard's key and header; the catalog's default jobs name it too:
``shared.catalog.DEFAULT_LABELER_VERSION``). v2 (2026-12-21): tracked movers' dynamic flow;
v3 (2026-12-21): the optical flow refined at far radar pixels (``flow_refine_win_px``)."""


class TrackConfig(BaseModel):
    """Movers tracked across frames (:mod:`supervision.tracking`): velocities for the points
    without an optical-flow target."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = Field(
        True,
        description="fit tracked movers' velocities over frames (arterial-car training drives: "
        "moving-point label EPE 0.235 -> 0.11 m; bench/bench_track_labels.py)",
    )
    window: int = Field(3, ge=1, description="frames either side of a frame in its fit")
    gate_m: float = Field(3.0, gt=0, description="largest centroid prediction error to link")
    centroid_sigma_m: float = Field(0.5, gt=0, description="std of a cluster's centroid")
    vr_sigma_mps: float = Field(
        0.3, gt=0, description="std of a point's radial velocity in the fit (limbs, extent)"
    )
    vertical_sigma_mps: float = Field(0.1, gt=0, description="prior toward no vertical motion")
    min_frames: int = Field(3, ge=2, description="fewest frames of a track in a fit")
    max_sigma_m: float = Field(0.15, gt=0, description="largest displacement std labelled")
    max_residual_mps: float | None = Field(
        None, gt=0, description="largest RMS Doppler residual of a fit labelled (None: any)"
    )
    robust_centroids: bool = Field(
        False, description="reweight every row (else only the Doppler rows) against outliers"
    )
    optical_min_speed_mps: float | None = Field(
        None, gt=0, description="tracks this fast also replace the camera's flow (None: never)"
    )


class SupervisionConfig(BaseModel):
    """How pseudo-labels are made from a log and a trajectory."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    doppler_k: float = Field(4.0, gt=0, description="dynamic when |v_r residual| > k·MAD-sigma")
    doppler_floor_mps: float = Field(0.3, gt=0, description="lowest residual threshold, m/s")
    doppler_cap_mps: float = Field(1.0, gt=0, description="highest residual threshold, m/s")
    optical_floor_px: float = Field(4.0, gt=0, description="optical residual threshold, px")
    optical_rel: float = Field(0.3, ge=0, description="... plus this share of the static flow")
    cluster_radius_m: float = Field(1.5, gt=0, description="neighbours within this distance")
    cluster_min_points: int = Field(
        2, ge=1, description="candidates confirmed in clusters this big"
    )
    flow_preset: Literal["ultrafast", "fast", "medium"] = Field(
        "ultrafast",
        description="DIS optical flow preset; at level 2 'ultrafast' costs 0.4x 'medium' and on "
        "development urban-car s700-706 and drone s710 gave the same static EPE and masks, "
        "dynamic EPE -5 % on average (2 of 8 drives 2-4 % worse), optical EPE +3 % on average "
        "(better on 6 of 8); BENCHMARKS.md, labelling speed",
    )
    flow_finest_scale: int | None = Field(
        2,
        ge=0,
        le=4,
        description="DIS finest pyramid level (0 = full resolution, None = the preset's); level "
        "2 of 'medium' labels 3-4x faster than its own level 1 at nearly the same quality "
        "(bench/bench_label_flow.py on training seeds)",
    )
    flow_refine_win_px: int | None = Field(
        9,
        ge=3,
        description="Lucas-Kanade refinement (this window, px) of DIS's flow at the radar pixels, "
        "both ways, from DIS's values (None: off): DIS at level 2 reads 0.56-0.83x of far movers' "
        "image motion. Arterial-car training drives: camera-solved movers' labels 0.083 -> 0.066 "
        "m, dynamic EPE 0.112 -> 0.101; VISC's s104 EPE 0.0214 -> 0.0198, moving 0.050 -> 0.041; "
        "development urban-car 700-703 and campus-drone 23 within +-3 % (BENCHMARKS.md, realistic "
        "radar)",
    )
    flow_refine_min_range_m: float = Field(
        20.0,
        ge=0,
        description="... only at points this far from the radar (small in the image; nearer "
        "movers, e.g. the drones' walkers, keep DIS's flow)",
    )
    fb_max_px: float = Field(1.0, gt=0, description="forward-backward optical-flow tolerance")
    texture_gradient_min: float = Field(
        4.0, ge=0, description="optical flow only near pixels with this smoothed gradient"
    )
    texture_window_px: int = Field(15, ge=1, description="... within this window")
    min_textured_share: float = Field(
        0.05, ge=0, le=1, description="an image with less textured area is blind (smoke)"
    )
    max_camera_gap_s: float = Field(0.06, gt=0, description="camera frame to radar stamp")
    gap_factor: float = Field(1.6, gt=1, description="an interval over this × median is a gap")
    flow_sigma_px: float = Field(1.0, gt=0, description="optical-flow std in the 3D solve")
    vr_sigma_mps: float = Field(0.1, gt=0, description="radial-velocity std in the 3D solve")
    radial_only_flow: bool = Field(
        True, description="dynamic points the camera misses get a flow along their ray from v_r"
    )
    doppler_cluster_flow: bool = Field(
        True, description="... solved per cluster from its points' v_r over several directions"
    )
    doppler_cluster_max_sigma_m: float = Field(
        0.03, gt=0, description="... used only where its std is below this in every direction"
    )
    doppler_cluster_max_residual_mps: float = Field(
        0.25, gt=0, description="... and only where one rigid motion fits its v_r (RMS)"
    )
    doppler_cluster_first: bool = Field(
        True,
        description="a cluster whose v_r fix its motion takes that over the camera's (training "
        "seeds: dynamic EPE -38 %, bench/bench_label_flow.py)",
    )
    blind_doppler_flow: bool = Field(
        True, description="where the camera is blind, movers still get their v_r-only flow"
    )
    own_radial_fill: bool = Field(
        True, description="a cluster-filled flow keeps the point's own line-of-sight motion"
    )
    cluster_outlier_m: float = Field(0.3, gt=0, description="points off the cluster median")
    track: TrackConfig = Field(default_factory=TrackConfig, description="movers over frames")

    def config_hash(self) -> str:
        """A short stable hash of the settings (the refinement's fields only when it is on:
        shards labelled without it keep the hash they had before it existed)."""
        data = self.model_dump()
        if data["flow_refine_win_px"] is None:
            del data["flow_refine_win_px"], data["flow_refine_min_range_m"]
        text = json.dumps(data, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]
