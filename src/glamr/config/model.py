"""Schemas of the ``model`` group (``conf/model/{infiller,traj_pred}.yaml``).

Network sizes default to the paper's values (supplementary sections 3 and 4).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from . import store


@dataclass
class AdamConfig:
    _target_: str = "torch.optim.Adam"
    _partial_: bool = True
    lr: float = 1e-3


@dataclass
class InfillerNetConfig:
    d_model: int = 256  # key / query / value dimension
    nhead: int = 8
    num_layers: int = 2  # transformer blocks per transformer module
    ff_dim: int = 512
    dropout: float = 0.1
    mlp_hidden: list[int] = field(default_factory=lambda: [512, 256])
    latent_dim: int = 128
    # True: decode a correction added (in 6D) to the slerp of the visible frames, zero at initialisation;
    # False: decode the pose itself (the paper's network)
    residual: bool = True
    # what the posterior q(z | .) reads: gap (the true pose minus the visible frames' slerp on the hidden
    # frames, and the visibility flag: what the condition lacks) | pose (the true pose of every frame, the paper's)
    posterior_input: str = "gap"


@dataclass
class InfillerConfig:
    _target_: str = "glamr.models.infiller.InfillerModule"
    body: Any = None
    default_window: int = 50
    window: int = 50  # ${data.window}
    context_frac: float = 0.2  # hc = round(context_frac * window)
    lookahead_frac: float = 0.2  # hl = round(lookahead_frac * window)
    net: InfillerNetConfig = field(default_factory=InfillerNetConfig)
    optimizer: AdamConfig = field(default_factory=AdamConfig)
    kl_weight: float = 1e-3
    # nats per latent dimension of batch-mean KL(q || p) left unpenalised (0: the plain KL term)
    kl_free_bits: float = 0.1
    # training steps over which the KL weight rises linearly from 0 to kl_weight (0: constant)
    kl_anneal_steps: int = 100
    # weight of the mean squared joint-position error (m^2, body-model joints) added to the 6D pose MSE
    joint_loss_weight: float = 1.0
    num_samples: int = 5  # N of the best-of-N sample error
    # training only: this many prior samples are decoded per window and the best one's reconstruction loss is
    # added with best_of_weight (the best-of-many sample objective; 0: off)
    best_of: int = 0
    best_of_weight: float = 1.0
    # the check against slerp (glamr.models.infiller.slerp_check): this many visible frames on each side of
    # every gap are hidden and filled by the network and by slerp (0: no check, always the network) ...
    check_frames: int = 6
    # ... and the network is kept where its joint error there is at most check_margin x slerp's (else slerp)
    check_margin: float = 1.1
    monitor: str = "val/sample_pa_mpjpe"
    # columns of a multirun's summary table (glamr.utils.sweep)
    sweep_metrics: list[str] = field(default_factory=lambda: ["test/sample_pa_mpjpe", "test/recon_pa_mpjpe",
                                                              "test/slerp_pa_mpjpe"])


@dataclass
class TrajPredNetConfig:
    lstm_hidden: int = 256
    lstm_layers: int = 2
    mlp_hidden: list[int] = field(default_factory=lambda: [512, 256])
    latent_dim: int = 128
    # psi = offset + scale * network output, per channel (dx, dy, z, dphi, eta6d) at 30 fps
    psi_offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.9, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    psi_scale: list[float] = field(default_factory=lambda: [0.03, 0.03, 0.1, 0.03, 0.05, 0.05, 0.05, 0.05, 0.05,
                                                            0.05])
    # input features: joint offsets from the rest pose / joint_scale (m), and velocities / velocity_scale
    # (m per frame) computed from the same joint positions
    joint_scale: float = 0.2
    input_velocity: bool = True
    velocity_scale: float = 0.05
    # the feet's odometry (the step and heading change the standing foot implies,
    # glamr.models.baselines.contact_odometry): none (the paper's network) | turn (the heading change is the
    # odometry's) | full (besides, input features and the base whose dx, dy the network scales)
    odometry: str = "none"


@dataclass
class TrajPredConfig:
    _target_: str = "glamr.models.traj_pred.TrajPredModule"
    body: Any = None
    default_window: int = 100
    window: int = 100  # ${data.window}
    net: TrajPredNetConfig = field(default_factory=TrajPredNetConfig)
    optimizer: AdamConfig = field(default_factory=lambda: AdamConfig(lr=1e-4))
    kl_weight: float = 1e-3
    num_samples: int = 5
    monitor: str = "val/pos_err"
    pose_noise_deg: float = 5.0  # training only: per-frame joint-rotation noise up to this std (degrees)
    arm_aug_prob: float = 0.5  # training only: fraction of sequences whose arms are decoupled (randomize_arms)
    arm_aug_deg: float = 30.0  # ... with a fixed posture change of up to this angle per arm joint
    torso_aug_deg: float = 0.0  # ... and of up to this angle per spine, neck and head joint
    sweep_metrics: list[str] = field(default_factory=lambda: ["test/pos_err", "test/final_pos_err",
                                                              "test/heading_deg_err", "test/straight_pos_err"])


def register() -> None:
    store("model", "infiller_schema", InfillerConfig)
    store("model", "traj_pred_schema", TrajPredConfig)
