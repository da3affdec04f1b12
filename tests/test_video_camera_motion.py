"""Camera motion from the static ground (glamr.video.camera_motion) on rendered ground-plane videos."""
import math

import numpy as np
import pytest
import torch

from glamr.body import build_body_model
from glamr.scenes.record import PersonTrack, SceneFormatError, SceneRecord, load_scene, save_scene
from glamr.video.camera_motion import estimate_camera_motion, ground_plane

pytest.importorskip("cv2")

W, H, FOCAL, HEIGHT = 320, 240, 300.0, 1.5
K = np.array([[FOCAL, 0, W / 2], [0, FOCAL, H / 2], [0, 0, 1.0]])
BOX = np.array([140.0, 40.0, 180.0, 150.0])


def _standing_person(body, F: int, tilt_deg: float = 0.0, lean: str = "x") -> PersonTrack:
    """A person standing 6 m in front of a level camera, feet on the floor 1.5 m below it, in every frame;
    ``tilt_deg``: the fitted body leans that far towards the camera (``lean`` x) or sideways (z; the floor's
    normal is taken off by it)."""
    from scipy.spatial.transform import Rotation

    ro = (Rotation.from_euler(lean, tilt_deg, degrees=True) * Rotation.from_rotvec([math.pi, 0.0, 0.0])).as_rotvec()
    with torch.no_grad():
        j = body(torch.zeros(1, 23, 3), global_orient=torch.as_tensor(ro, dtype=torch.float32)[None]).joints[0]
    toes_y = float(j[[10, 11], 1].max())  # camera y is down: the lowest toe has the largest y
    trans = np.array([0.0, HEIGHT - 0.03 - toes_y, 6.0])  # toes 3 cm above the floor (foot_height)
    z = np.zeros((F, 24, 3), np.float32)
    return PersonTrack(frames=np.arange(F), bbox=np.tile(BOX, (F, 1)), vis=np.ones(F, bool),
                       est_body_pose=np.zeros((F, 23, 3), np.float32), est_root_orient=np.tile(ro, (F, 1)),
                       est_trans=np.tile(trans, (F, 1)), est_betas=np.zeros(0, np.float32), kp2d=z)


def _scene(body, F: int, tilt_deg: float = 0.0, lean: str = "x") -> SceneRecord:
    return SceneRecord(name="ground", fps=30.0, image_size=np.array([W, H]), K=K, num_frames=F,
                       persons=[_standing_person(body, F, tilt_deg, lean)]).validate()


def _cameras(F: int, step: float = 0.05, yaw_deg: float = 0.5, axis: int = 2) -> np.ndarray:
    """Camera -> world ``(F, 4, 4)``: forward along its optical axis (``axis`` 0: sideways), turning about
    its (vertical) y axis; the world is camera 0's frame, so the floor is y = HEIGHT in every camera."""
    C = np.tile(np.eye(4), (F, 1, 1))
    for t in range(1, F):
        a = math.radians(yaw_deg)
        R = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
        step_T = np.eye(4)
        step_T[:3, :3], step_T[:3, 3] = R, np.eye(3)[axis] * step
        C[t] = C[t - 1] @ step_T
    return C


def _render(C: np.ndarray, textured: bool = True) -> list[np.ndarray]:
    """Gray frames of a textured floor (y = HEIGHT in world) seen by the cameras ``C``; grey sky."""
    import cv2

    rng = np.random.default_rng(0)
    res = 0.01  # m per texture pixel, the floor x in [-10, 10], z in [-2, 18]
    tex = rng.random((2000, 2000)).astype(np.float32)
    tex = cv2.GaussianBlur(tex, (0, 0), 2.0)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX) if textured else np.full_like(tex, 128.0)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    r = np.stack([(u - W / 2) / FOCAL, (v - H / 2) / FOCAL, np.ones_like(u)], -1)
    frames = []
    for c in C:
        rw = r @ c[:3, :3].T  # ray directions in the world
        down = rw[..., 1] > 1e-6
        lam = np.where(down, (HEIGHT - c[1, 3]) / np.where(down, rw[..., 1], 1.0), -1.0)
        X = c[:3, 3] + lam[..., None] * rw
        mx = ((X[..., 0] + 10.0) / res).astype(np.float32)
        my = ((X[..., 2] + 2.0) / res).astype(np.float32)
        img = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderValue=128.0)
        img[~(lam > 0) | (lam * r[..., 2] > 30)] = 128.0
        frames.append(img.astype(np.uint8))
    return frames


def test_ground_plane_from_the_feet():
    body = build_body_model(None)
    up, height, seen = ground_plane(_scene(body, 5), body)
    assert np.allclose(up, [0.0, -1.0, 0.0], atol=1e-4) and seen.all()
    assert np.allclose(height, -HEIGHT, atol=0.01)  # up . X = -1.5 on a floor 1.5 m below the camera


def test_camera_motion_from_a_rendered_floor_is_metric():
    body = build_body_model(None)
    F = 8
    C = _cameras(F)
    cm = estimate_camera_motion(iter(_render(C)), _scene(body, F), body)
    assert cm.rel.shape == (F - 1, 4, 4) and (cm.weight == 1).all() and (cm.inliers >= 30).all()
    true = np.linalg.inv(C[1:]) @ C[:-1]  # T_{c_{t+1} <- c_t}
    assert np.abs(cm.rel[:, :3, 3] - true[:, :3, 3]).max() < 0.01  # 1 cm of a 5 cm step (yaw and sideways
    # motion trade off over a floor); the path's length -- the metric scale -- within 6 %
    cos = np.clip((np.einsum("tij,tij->t", cm.rel[:, :3, :3], true[:, :3, :3]) - 1) / 2, -1, 1)
    assert np.degrees(np.arccos(cos)).max() < 0.1
    assert cm.path_length == pytest.approx(0.05 * (F - 1), rel=0.06)


def test_a_camera_that_only_turns_measures_no_step_with_the_floor_taken_tilted():
    """A panning camera (1 degree per frame, no translation) over a floor whose normal the people give 6 degrees
    off: the floor points are lifted at scales that change as the camera turns, which a rigid fit of the lifted
    points reads as steps along the optical axis; fitted in the image, a rotation explains the flow at any
    depth, so no step is measured."""
    body = build_body_model(None)
    F = 8
    C = _cameras(F, step=0.0, yaw_deg=1.0)
    scene = _scene(body, F, tilt_deg=6.0)
    up, _, _ = ground_plane(scene, body)
    assert math.degrees(math.acos(abs(float(up[1])))) > 5.0  # the floor is taken tilted
    cm = estimate_camera_motion(iter(_render(C)), scene, body)
    assert (cm.weight == 1).all()
    # a few mm per step, sideways (a small turn and a sideways step look alike on this small image); the
    # 3D fit of the lifted points measures 3.5 cm per step here
    assert np.linalg.norm(cm.rel[:, :3, 3], axis=-1).max() < 0.01 and cm.path_length < 0.04
    true = np.linalg.inv(C[1:]) @ C[:-1]
    cos = np.clip((np.einsum("tij,tij->t", cm.rel[:, :3, :3], true[:, :3, :3]) - 1) / 2, -1, 1)
    assert np.degrees(np.arccos(cos)).max() < 0.1
    # every pair proposes a tilt when none has to step (tilt_min_step 0, tilt_min_pairs 1), but a turn cannot
    # see the floor's tilt, so none explains the pixels better and the people's normal stays
    cm0 = estimate_camera_motion(iter(_render(C)), scene, body, {"tilt_min_step": 0.0, "tilt_min_pairs": 1})
    assert np.allclose(cm0.up, up, atol=1e-6) and np.allclose(cm0.rel, cm.rel)


def test_a_moving_camera_fits_the_floor_tilt_the_people_got_wrong():
    """A camera stepping 10 cm sideways per frame over a floor whose normal the people give 6 degrees off (they
    lean sideways): the moving pairs see the floor's roll in its flow, the normal comes back within 1.5 degrees
    and the steps' errors drop; camera_motion.tilt_sigma=0 keeps the people's normal, and so do too few pairs
    (tilt_min_pairs), pairs that step less than tilt_min_step, or a correction beyond tilt_max."""
    body = build_body_model(None)
    F = 20
    C = _cameras(F, step=0.1, yaw_deg=0.0, axis=0)
    scene = _scene(body, F, tilt_deg=6.0, lean="z")
    frames = _render(C)
    true = np.linalg.inv(C[1:]) @ C[:-1]

    def errors(cfg):
        cm = estimate_camera_motion(iter(frames), scene, body, cfg)
        normal = math.degrees(math.acos(min(1.0, abs(float(cm.up[1])))))  # the true normal is camera -y
        cos = np.clip((np.einsum("tij,tij->t", cm.rel[:, :3, :3], true[:, :3, :3]) - 1) / 2, -1, 1)
        step = np.linalg.norm(cm.rel[:, :3, 3] - true[:, :3, 3], axis=-1).mean()
        return normal, float(np.degrees(np.arccos(cos)).mean()), float(step)

    fitted, kept = errors(None), errors({"tilt_sigma": 0.0})
    assert kept[0] > 5.0 and fitted[0] < 1.5, (fitted, kept)
    assert fitted[1] < kept[1] and fitted[2] < kept[2], (fitted, kept)
    assert errors({"tilt_min_pairs": F}) == kept  # F - 1 pairs: too few
    assert errors({"tilt_min_step": 0.2}) == kept  # no pair steps 20 cm
    assert errors({"tilt_max": 0.05}) == kept  # the 6 degree correction is beyond 0.05 rad


def test_a_textureless_floor_measures_nothing():
    body = build_body_model(None)
    F = 4
    cm = estimate_camera_motion(iter(_render(_cameras(F), textured=False)), _scene(body, F), body)
    assert (cm.weight == 0).all() and cm.path_length == 0.0
    assert np.allclose(cm.rel, np.eye(4))


def test_scene_record_carries_measured_camera_motion(tmp_path):
    body = build_body_model(None)
    F = 4
    rel = np.tile(np.eye(4, dtype=np.float32), (F - 1, 1, 1))
    rel[:, 2, 3] = -0.05
    scene = _scene(body, F)
    scene.cam_rel, scene.cam_rel_w = rel, np.array([1.0, 0.0, 1.0], np.float32)
    back = load_scene(save_scene(scene, tmp_path / "s.npz"))
    assert np.allclose(back.cam_rel, rel) and np.allclose(back.cam_rel_w, [1, 0, 1])
    assert load_scene(save_scene(_scene(body, F), tmp_path / "none.npz")).cam_rel is None
    bad = _scene(body, F)
    bad.cam_rel = rel
    with pytest.raises(SceneFormatError, match="cam_rel_w"):
        bad.validate()
    bad.cam_rel_w = np.ones(F, np.float32)  # one weight too many
    with pytest.raises(SceneFormatError, match="cam_rel_w"):
        bad.validate()
