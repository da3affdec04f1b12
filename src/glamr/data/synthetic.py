"""Procedural, licence-free human motion on the SMPL tree (the embedded default motion source).

Each sequence is a random plan of activities (standing idle, walking forwards or backwards, running,
side steps, turning on the spot, jumps) with smooth transitions (starting, stopping, speeding up),
smooth heading changes, and arm gestures (wave, point, reach up, clap) laid over them. Legs follow a gait
cycle with a speed-dependent stride, cadence and duty factor (stance fraction); knees flex in swing, arms
swing against the legs, the torso leans with speed and into turns. Stepping forwards, the stance foot rolls
over its toe in the second half of stance (the heel rises, the knee flexes into the swing), so the stride
comes from the knee and the foot as well as the hip's sweep, as in human gait (at walking speeds the thigh
swings about as many degrees per metre of stride as in captured walks: docs/RESULTS.md, generator v10).

Turns show in the body pose, as in real motion (the trajectory predictor sees the body pose only): a foot
on the ground keeps its world yaw while the pelvis turns over it (the hip turns the other way), the swing
foot is turned to where the body will face half-way through its next stance, and the spine and head lead
into the turn.

Foot contact: the root is moved so that the feet in stance stay where they were put down (the root
displacement is the weighted mean of the stance toes' displacement in the body's own motion: a flat foot's
toe moves with its ankle, a rolling foot turns about it), and vertically so that the lowest foot point
touches the ground; flight phases (running, jumps) are ballistic. Body proportions vary per sequence through
the body model's shape vector.

World frame: z up, metres, 30 fps. A person standing with heading ``phi`` has
``root_orient = rot_z(phi) @ rot_x(+90 deg)`` (SMPL's y-up body frame stood up in the z-up world).
Every sequence draws from its own ``np.random.default_rng([seed, index])``: deterministic by seed, and
sequence ``i`` does not depend on how many others are generated.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import roma
import torch
from scipy.ndimage import gaussian_filter1d

from ..body import BodyModel, SkeletonBodyModel
from .record import MotionSequence
from .resample import slerp_rotvec, torch_threads, true_runs

__all__ = ["generate_motion", "regenerate_turning", "ACTIVITIES", "GRAVITY"]

GRAVITY = 9.81
ACTIVITIES = ("idle", "walk", "run", "sidestep", "turn", "jump")
#: relative frequency of each activity in a plan
_ACTIVITY_P = {"idle": 0.17, "walk": 0.33, "run": 0.16, "sidestep": 0.12, "turn": 0.1, "jump": 0.12}
_DEG = math.pi / 180.0
#: the hip's fore-aft sweep relative to a straight leg's that alone would make the stride
_HIP_SWEEP = 0.7
#: knee flexion and heel rise at toe-off, walking or running forwards: the stance foot rolls over its toe
_ROLL_KNEE = 25 * _DEG
_ROLL_HEEL = 45 * _DEG


# ----------------------------------------------------------------------------------------------- rotations
def _rx(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(*a.shape, 3, 3)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(*a.shape, 3, 3)


def _rz(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*a.shape, 3, 3)


_MIRROR = np.diag([-1.0, 1.0, 1.0])


def _mirror(R: np.ndarray) -> np.ndarray:
    """Left-side rotation -> the right side's (reflection across the body's sagittal plane)."""
    return _MIRROR @ R @ _MIRROR


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


# -------------------------------------------------------------------------------------------------- the plan
@dataclass
class _Segment:
    kind: str
    start: int
    stop: int
    speed: float = 0.0
    direction: float = 0.0  # stepping direction in the body frame: 0 forward, +pi/2 left, pi backward
    turn: float = 0.0  # heading rate, rad/s
    jump_speed: float = 0.0


def _plan(rng: np.random.Generator, T: int, fps: float) -> list[_Segment]:
    kinds, probs = list(_ACTIVITY_P), np.array(list(_ACTIVITY_P.values()))
    segs: list[_Segment] = []
    t = 0
    prev = None
    while t < T:
        p = probs.copy()
        if prev is not None:
            p[kinds.index(prev)] *= 0.35  # favour changes of activity
        kind = str(rng.choice(kinds, p=p / p.sum()))
        if kind == "jump" and prev in (None, "jump"):
            kind = "idle"
        seg = _Segment(kind, t, t)
        if kind == "idle":
            dur = rng.uniform(1.0, 3.0)
        elif kind == "walk":
            dur = rng.uniform(2.0, 6.0)
            if rng.random() < 0.15:
                seg.speed, seg.direction = rng.uniform(0.4, 0.9), math.pi
            else:
                seg.speed = rng.uniform(0.6, 1.8)
            seg.turn = rng.choice([0.0, rng.uniform(-0.9, 0.9)], p=[0.35, 0.65])
        elif kind == "run":
            dur = rng.uniform(2.0, 5.0)
            seg.speed = rng.uniform(2.0, 4.0)
            seg.turn = rng.choice([0.0, rng.uniform(-0.5, 0.5)])
        elif kind == "sidestep":
            dur = rng.uniform(1.2, 3.0)
            seg.speed, seg.direction = rng.uniform(0.25, 0.6), rng.choice([-1.0, 1.0]) * math.pi / 2
        elif kind == "turn":
            dur = rng.uniform(1.0, 2.5)
            seg.speed, seg.turn = 0.05, rng.choice([-1.0, 1.0]) * rng.uniform(0.8, 1.8)
        else:  # jump
            dur = rng.uniform(1.3, 1.7)
            seg.jump_speed = rng.choice([0.0, rng.uniform(0.5, 1.6)])
        seg.stop = min(T, t + max(int(round(dur * fps)), 2))
        segs.append(seg)
        t, prev = seg.stop, kind
    return segs


# ------------------------------------------------------------------------------------------------ one motion
def _hermite_swing(u: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Swing-phase hip sweep from -1 to +1 over u in [0, 1] with end slopes ``m`` (matches the stance sweep)."""
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    return -h00 + m * h10 + h01 + m * h11


def _foot_yaw(heading: np.ndarray, stance: np.ndarray) -> np.ndarray:
    """Yaw of one foot relative to the pelvis heading: held in the world while the foot is on the ground
    (planted at the heading of mid-stance), turned smoothly during the swing to its next planted yaw."""
    T = len(heading)
    starts, stops = true_runs(stance)
    if len(starts) == 0:
        return np.zeros(T)
    foot = np.full(T, np.nan)
    for a, b in zip(starts, stops):
        foot[a:b] = heading[(a + b - 1) // 2]
    for b, a in zip(stops[:-1], starts[1:]):  # swing between two stances
        u = (np.arange(b, a) - b + 1) / (a - b + 1)
        foot[b:a] = foot[b - 1] + (foot[a] - foot[b - 1]) * _smoothstep(u)
    rel = foot - heading
    rel[:starts[0]] = rel[starts[0]]
    rel[stops[-1]:] = rel[stops[-1] - 1]
    return rel


def _leg(phase: np.ndarray, duty: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gait pattern of one leg at cycle phase ``phase`` in [0, 1): sweep s, lift l, stance mask, weight, swing u,
    and the roll-over r (0 until mid-stance, rising to 1 at toe-off, falling back to 0 over early swing)."""
    stance = phase < duty
    ps = np.clip(phase / duty, 0.0, 1.0)
    u = np.clip((phase - duty) / (1.0 - duty), 0.0, 1.0)
    s = np.where(stance, 1.0 - 2.0 * ps, _hermite_swing(u, -2.0 * (1.0 - duty) / duty))
    lift = np.where(stance, 0.0, np.sqrt(np.sin(math.pi * u)))  # foot clears the ground until touch-down
    weight = np.where(stance, np.sin(math.pi * ps) + 0.05, 0.0)
    roll = np.where(stance, _smoothstep(np.clip(2.0 * ps - 1.0, 0.0, 1.0)),
                    1.0 - _smoothstep(np.clip(u / 0.4, 0.0, 1.0)))
    return s, lift, stance, weight, u, roll


def _one_motion(rng: np.random.Generator, T: int, fps: float, body: BodyModel, name: str,
                extra_turn: np.ndarray | None = None) -> MotionSequence:
    dt = 1.0 / fps
    t = np.arange(T) * dt
    segs = _plan(rng, T, fps)
    # per-sequence style
    cadence = rng.uniform(0.92, 1.08)
    arm_gain = rng.uniform(0.6, 1.3)
    knee_gain = rng.uniform(0.85, 1.2)
    lean_gain = rng.uniform(0.5, 1.5)
    width = rng.uniform(1.0, 4.0) * _DEG
    head_pitch = rng.uniform(-6, 6) * _DEG
    arm_down = rng.uniform(68, 80) * _DEG
    betas = np.clip(rng.normal(0.0, 0.8, size=max(body.num_betas, 1)), -2.0, 2.0).astype(np.float32)

    # piecewise-constant targets, smoothed into transitions
    gait, speed, sdir_c, sdir_s, duty, freq, turn, run = (np.zeros(T) for _ in range(8))
    crouch, flight, jump_vel, tuck = np.zeros(T), np.zeros(T, bool), np.zeros(T), np.zeros(T)
    jumping = np.zeros(T)
    arm_up = np.zeros(T)  # jump arm swing (negative: back)
    for sg in segs:
        sl = slice(sg.start, sg.stop)
        sdir_c[sl], sdir_s[sl] = math.cos(sg.direction), math.sin(sg.direction)
        turn[sl] = sg.turn
        duty[sl], freq[sl] = 0.5, 0.9  # 0.5: single support, flat feet stay consistent
        if sg.kind in ("walk", "sidestep", "turn"):
            gait[sl], speed[sl] = 1.0, sg.speed
            freq[sl] = (0.65 + 0.22 * sg.speed) if sg.kind == "walk" else 0.9
        elif sg.kind == "run":
            gait[sl], speed[sl], run[sl], duty[sl] = 1.0, sg.speed, 1.0, 0.38
            freq[sl] = 1.22 + 0.08 * sg.speed
        elif sg.kind == "jump":
            n = sg.stop - sg.start
            jumping[sl] = 1.0
            tau = rng.uniform(0.35, 0.5)  # flight time
            lt = np.arange(n) * dt
            t_push, t_off = 0.35, 0.5
            t_land = t_off + tau
            crouch[sl] = np.where(lt < t_push, _smoothstep(lt / t_push),
                                  np.where(lt < t_off, 1.0 - _smoothstep((lt - t_push) / (t_off - t_push)),
                                           np.where(lt < t_land, 0.0,
                                                    0.7 * np.sin(math.pi * np.clip((lt - t_land) / 0.6, 0, 1)))))
            fl = (lt >= t_off) & (lt < t_land)
            flight[sl] = fl
            jump_vel[sl] = np.where(fl, sg.jump_speed, 0.0)
            tuck[sl] = np.where(fl, np.sin(math.pi * np.clip((lt - t_off) / tau, 0, 1)), 0.0)
            arm_up[sl] = np.where(lt < t_push, -_smoothstep(lt / t_push),
                                  np.where(lt < t_land, _smoothstep((lt - t_push) / 0.25), 0.0)) \
                * np.where(lt < t_land + 0.5, 1.0, 0.0)
    sig = 0.3 * fps
    gait, speed, run = (gaussian_filter1d(x, sig, mode="nearest") for x in (gait, speed, run))
    sdir_c, sdir_s = (gaussian_filter1d(x, sig, mode="nearest") for x in (sdir_c, sdir_s))
    duty, freq = (gaussian_filter1d(x, sig, mode="nearest") for x in (duty, freq))
    turn = gaussian_filter1d(turn, 0.5 * fps, mode="nearest")
    if extra_turn is not None:  # a heading rate (rad/s) laid over the plan's, with every turn cue it brings
        turn = turn + np.asarray(extra_turn, np.float64)[:T]
    gait = gait * (1.0 - np.clip(gaussian_filter1d(jumping, 0.08 * fps, mode="nearest") * 1.5, 0, 1))
    arm_up = gaussian_filter1d(arm_up, 0.05 * fps, mode="nearest")
    direction = np.arctan2(sdir_s, sdir_c)
    freq = freq * cadence

    # legs
    rest = body.rest_joints(torch.as_tensor(betas)[None])[0].double().numpy() if body.num_betas else \
        body.rest_joints(None).double().numpy()
    leg_len = float(np.linalg.norm(rest[1] - rest[4]) + np.linalg.norm(rest[4] - rest[7]))
    amp = np.arcsin(np.clip(speed * duty / (2.0 * leg_len * freq * np.maximum(gait, 1e-3)), 0.0, math.sin(40 * _DEG)))
    amp *= gait * _HIP_SWEEP
    cyc = np.cumsum(freq) * dt + rng.random()
    legs = {side: _leg(np.mod(cyc + off, 1.0), duty) for side, off in (("L", 0.0), ("R", 0.5))}
    lift_knee = (55 + 45 * run) * _DEG * knee_gain
    lift_hip = (14 + 26 * run) * _DEG
    stance_knee = (8 + 17 * run) * _DEG
    cos_d, sin_d = np.cos(direction), np.sin(direction)
    lean = lean_gain * (0.02 * speed + 0.08 * run) * np.where(cos_d < 0, -0.5, 1.0)
    bank = -np.arctan(speed * turn / GRAVITY)  # lean into turns
    pelvis_pitch = 0.3 * lean + 0.15 * crouch
    sway = gaussian_filter1d(rng.normal(0, 1, T), 0.8 * fps) * 3 * (1 - gait) * _DEG * 6
    heading_rel = np.cumsum(turn) * dt  # heading change since the first frame (its start is drawn below)
    pelvis_yaw = -gait * 6 * _DEG * legs["L"][0] * cos_d
    R_local = np.tile(np.eye(3), (T, 24, 1, 1))
    contact_w = np.zeros((T, 2))
    stance_mask = np.zeros((T, 2), bool)
    for k, (side, sign) in enumerate((("L", 1.0), ("R", -1.0))):
        s, lift, stance, w, u, roll = legs[side]
        lift = lift * gait
        roll = roll * gait * np.clip(cos_d, 0.0, 1.0)  # stepping forwards only
        flex = amp * s * cos_d + lift_hip * lift + crouch * 70 * _DEG + tuck * 25 * _DEG
        lateral_world = amp * (sin_d * s + np.abs(sin_d) * sign)  # + = foot towards the body's left
        outward = sign * lateral_world + width + sign * sway
        knee = gait * (stance_knee * np.where(stance, np.sin(math.pi * np.clip(np.mod(cyc + (0 if side == "L" else .5), 1) / duty, 0, 1)), 0)
                       + lift_knee * lift) + crouch * 110 * _DEG + tuck * 50 * _DEG
        knee = np.maximum(knee, _ROLL_KNEE * knee_gain * roll)
        toe_off = np.where(stance, 0.0, gait * 18 * _DEG * np.sin(math.pi * np.clip(u / 0.35, 0, 1)) * (u < 0.35))
        toe_off = np.maximum(toe_off, _ROLL_HEEL * roll)
        ankle = flex - knee - pelvis_pitch + toe_off - gait * 6 * _DEG * lift + tuck * 20 * _DEG
        hip_R = _rz(outward) @ _rx(-flex)
        knee_R, ankle_R = _rx(knee), _rx(ankle)
        if sign < 0:
            hip_R, knee_R, ankle_R = _mirror(hip_R), _mirror(knee_R), _mirror(ankle_R)
        # the planted foot does not spin on the ground: the hip takes up the pelvis' turn (about body y = up)
        foot_yaw = np.clip(_foot_yaw(heading_rel + pelvis_yaw, stance & (gait > 0.1)), -35 * _DEG, 35 * _DEG)
        hip_R = _ry(foot_yaw * np.clip(2.0 * gait, 0.0, 1.0)) @ hip_R
        R_local[:, 1 + k], R_local[:, 4 + k], R_local[:, 7 + k] = hip_R, knee_R, ankle_R
        w_k = np.where(stance, gait * w + (1 - gait) * 0.5, (1 - gait) ** 3 * 0.5)
        contact_w[:, k] = np.where(flight, 0.0, w_k)
        stance_mask[:, k] = (stance | (gait < 0.1)) & ~flight

    breathe = 1.0 * _DEG * np.sin(2 * math.pi * 0.25 * t + rng.random() * 6)
    spine_pitch = (0.7 * lean + 0.2 * crouch) / 3 + breathe / 3
    turn_lead = np.clip(0.3 * turn, -0.5, 0.5)  # the upper body leads into a turn (rad per rad/s)
    for j in (3, 6, 9):
        R_local[:, j] = _ry((-0.6 * pelvis_yaw + turn_lead) / 3) @ _rx(spine_pitch)
    look = gaussian_filter1d(rng.normal(0, 1, T), 1.0 * fps) * 25 * _DEG * (1 - 0.7 * gait) * 3 + 0.6 * turn_lead
    R_local[:, 12] = _rx(-0.4 * lean + 0.5 * head_pitch)
    R_local[:, 15] = _ry(np.clip(look, -40 * _DEG, 40 * _DEG)) @ _rx(-0.3 * lean + 0.5 * head_pitch)

    # arms: lowered, swinging against the legs; elbows flex more when running; jump swing
    arm_amp = gait * arm_gain * (10 + 10 * np.minimum(speed, 2.0) + 10 * run) * _DEG * np.abs(cos_d)
    elbow0 = (12 + 70 * run) * _DEG + 20 * _DEG * crouch
    arm_rot = {}
    for side, other in (("L", "R"), ("R", "L")):
        swing = -arm_amp * legs[other][0] + arm_up * (-110 * _DEG) * (arm_up > 0) + arm_up * 45 * _DEG * (arm_up < 0) * -1
        shoulder = _rx(swing) @ _rz(-(arm_down - 50 * _DEG * np.clip(arm_up, 0, 1)) * np.ones(T))
        elbow = _ry(-(elbow0 + 15 * _DEG * np.maximum(-swing, 0) / 0.5))
        arm_rot[side] = (shoulder, elbow)
    # gestures: wave, point, reach up, clap, blended in with an envelope
    gest_env = {"L": np.zeros(T), "R": np.zeros(T)}
    gest_rv = {side: [roma.rotmat_to_rotvec(torch.as_tensor(arm_rot[side][i])).numpy() for i in range(2)]
               for side in ("L", "R")}
    targets = {side: [g.copy() for g in gest_rv[side]] for side in ("L", "R")}
    for sg in segs:
        if sg.kind not in ("idle", "walk", "turn") or rng.random() > (0.6 if sg.kind == "idle" else 0.25):
            continue
        n = sg.stop - sg.start
        dur = min(n, int(rng.uniform(1.5, 3.0) * fps))
        if dur < int(fps):
            continue
        a = sg.start + int(rng.integers(0, n - dur + 1))
        sl = slice(a, a + dur)
        lt = np.arange(dur) * dt
        env = _smoothstep(lt / 0.4) * _smoothstep((lt[::-1]) / 0.4)
        kind = str(rng.choice(["wave", "point", "reach", "clap"]))
        sides = ["L", "R"] if kind == "clap" or (kind == "reach" and rng.random() < 0.5) else [str(rng.choice(["L", "R"]))]
        for side in sides:
            if kind == "wave":
                sh = _rz(np.full(dur, 25 * _DEG))
                el = _rz(90 * _DEG + 25 * _DEG * np.sin(2 * math.pi * 2.0 * lt))
            elif kind == "point":
                sh = _rz(np.full(dur, rng.uniform(-10, 20) * _DEG)) @ _ry(np.full(dur, -rng.uniform(60, 95) * _DEG))
                el = _ry(np.full(dur, -5 * _DEG))
            elif kind == "reach":
                sh = _rz(np.full(dur, rng.uniform(60, 85) * _DEG))
                el = _ry(np.full(dur, -10 * _DEG))
            else:
                sh = _ry(-(75 * _DEG + 12 * _DEG * (1 + np.sin(2 * math.pi * 2.5 * lt))))
                el = _ry(np.full(dur, -35 * _DEG))
            if side == "R":
                sh, el = _mirror(sh), _mirror(el)
            targets[side][0][sl] = roma.rotmat_to_rotvec(torch.as_tensor(sh)).numpy()
            targets[side][1][sl] = roma.rotmat_to_rotvec(torch.as_tensor(el)).numpy()
            gest_env[side][sl] = np.maximum(gest_env[side][sl], env)
    pose_rv = roma.rotmat_to_rotvec(torch.as_tensor(R_local)).numpy()
    for k, side in enumerate(("L", "R")):
        e = torch.as_tensor(gest_env[side])
        for i, j in enumerate((16 + k, 18 + k)):
            base = torch.as_tensor(gest_rv[side][i] if side == "L" else gest_rv[side][i])
            if side == "R":  # right arm signals were built in the left convention
                base = roma.rotmat_to_rotvec(torch.as_tensor(_mirror(arm_rot["R"][i])))
                if not gest_env["R"].any():
                    pose_rv[:, j] = base.numpy()
                    continue
                tgt = torch.as_tensor(np.where(gest_env["R"][:, None] > 0, targets["R"][i], base.numpy()))
            else:
                tgt = torch.as_tensor(targets["L"][i])
            pose_rv[:, j] = slerp_rotvec(base, tgt, e).numpy()
    wrist_noise = gaussian_filter1d(rng.normal(0, 1, (T, 2, 3)), 0.5 * fps, axis=0) * 8 * _DEG * 3
    pose_rv[:, 20:22] += wrist_noise

    # root orientation: heading, stood up, pelvis yaw / pitch / bank
    heading = rng.uniform(-math.pi, math.pi) + heading_rel
    R_root = _rz(heading) @ _rx(np.full(T, math.pi / 2)) @ _rz(bank) @ _ry(pelvis_yaw) @ _rx(pelvis_pitch)
    root_rv = roma.rotmat_to_rotvec(torch.as_tensor(R_root)).numpy()

    # contact-driven root translation
    with torch.no_grad():
        j0 = body(torch.as_tensor(pose_rv[:, 1:]), global_orient=torch.as_tensor(root_rv),
                  betas=torch.as_tensor(betas, dtype=torch.float64)).joints.numpy()
    ankles, toes = j0[:, [7, 8]], j0[:, [10, 11]]
    floor_y = rest[[10, 11], 1].mean() - 0.02 * (rest[15, 1] - rest[10, 1]) / 0.878
    ankle_off, toe_off_h = rest[7, 1] - floor_y, rest[10, 1] - floor_y
    # a stance foot stands on its toe: flat, the toe moves with the ankle; rolling, the foot turns about it
    d_anchor = np.diff(toes[..., :2], axis=0)  # (T-1, 2, 2)
    wsum = contact_w[1:].sum(1)
    disp = np.zeros((T, 2))
    forward_w = R_root[:, :2, 2]  # body z axis in world xy
    last = np.zeros(2)
    for i in range(1, T):
        if flight[i]:
            fw = forward_w[i] / max(np.linalg.norm(forward_w[i]), 1e-9)
            last = fw * jump_vel[i] * dt if jump_vel[i] > 0 or flight[i] else last
            disp[i] = last
        elif wsum[i - 1] > 1e-6:
            last = -(contact_w[i, :, None] * d_anchor[i - 1]).sum(0) / wsum[i - 1]
            disp[i] = last
        else:
            disp[i] = last
    ground = np.minimum(ankles[..., 2] - ankle_off, toes[..., 2] - toe_off_h).min(1)
    z = -ground
    # flight: interpolate the ground-contact height across, add the ballistic arc
    air = flight | (contact_w.sum(1) <= 1e-6)
    if air.any():
        for a, b in zip(*true_runs(air)):
            za = z[a - 1] if a > 0 else z[b if b < T else a]
            zb = z[b] if b < T else za
            n = b - a + 1
            s_ = (np.arange(a, b) - a + 1) * dt
            tau = n * dt
            z[a:b] = za + (zb - za) * (s_ / tau) + 0.5 * GRAVITY * s_ * (tau - s_)
    trans = np.zeros((T, 3))
    trans[:, :2] = np.cumsum(disp, 0) + rng.uniform(-1.0, 1.0, 2)
    trans[:, 2] = z
    labels = [(sg.kind, sg.start, sg.stop) for sg in segs]
    return MotionSequence(
        name=name, source="synthetic", fps=float(fps), root_orient=root_rv.astype(np.float32),
        body_pose=pose_rv[:, 1:].astype(np.float32), trans=trans.astype(np.float32), betas=betas,
        gender="neutral", meta={"activities": labels, "contact": stance_mask & ~air[:, None]},
    )


def regenerate_turning(seq: MotionSequence, extra_turn: np.ndarray, body: BodyModel | None = None
                       ) -> MotionSequence | None:
    """``seq`` (a :func:`generate_motion` sequence or a prefix of one; ``meta["procedural"]`` = ``[seed, index,
    length range, length]``) made again with the heading rate ``extra_turn (T,)`` (rad/s) added to its plan's:
    the same plan, style and shape, the path turned by the integral of ``extra_turn``, and the body turning as it
    does in the generator's own turns (stance foot held, swing foot and spine leading, lean into the turn).
    None for other motion."""
    key = (seq.meta or {}).get("procedural")
    if key is None:
        return None
    body = body if body is not None else SkeletonBodyModel()
    rng = np.random.default_rng([int(key[0]), int(key[1])])
    if key[2] is not None:  # the length draw of generate_motion, repeated so the plan's draws line up
        rng.integers(key[2][0], key[2][1] + 1)
    T = int(key[3])
    extra = np.zeros(T)
    n = min(seq.num_frames, T)
    extra[:n] = np.asarray(extra_turn, np.float64)[:n]
    with torch_threads(1):
        out = _one_motion(rng, T, seq.fps, body, seq.name, extra_turn=extra)
    out.meta["procedural"] = list(key)
    return out.slice(0, seq.num_frames) if seq.num_frames < T else out


def generate_motion(num_sequences: int, num_frames: int | tuple[int, int] = 300, seed: int = 0,
                    body: BodyModel | None = None, fps: float = 30.0, prefix: str = "synthetic",
                    start_index: int = 0) -> list[MotionSequence]:
    """``num_sequences`` procedural motions of ``num_frames`` frames (or a random length in ``[lo, hi]``).

    Args:
        seed: sequence ``i`` uses ``np.random.default_rng([seed, start_index + i])`` only.
        body: the body model whose proportions the motion is built for (default: the skeleton model); the
            sequence's ``betas`` are drawn in that model's shape space (``body.num_betas``).
    Returns:
        :class:`MotionSequence` list, world z-up, ``fps``; ``meta["activities"]`` lists ``(kind, start, stop)``
        and ``meta["contact"]`` ``(T, 2)`` the left/right foot contact.
    """
    body = body if body is not None else SkeletonBodyModel()
    out = []
    with torch_threads(1):
        for i in range(num_sequences):
            rng = np.random.default_rng([int(seed), int(start_index + i)])
            T = int(num_frames) if np.isscalar(num_frames) else int(rng.integers(num_frames[0], num_frames[1] + 1))
            m = _one_motion(rng, max(T, 2), fps, body, f"{prefix}_{start_index + i:05d}")
            # how to make it again: its RNG key, the length range it drew from (None: fixed length), its length
            m.meta["procedural"] = [int(seed), int(start_index + i),
                                    None if np.isscalar(num_frames) else [int(num_frames[0]), int(num_frames[1])],
                                    max(T, 2)]
            out.append(m)
    return out
