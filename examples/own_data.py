"""Write the files of "Your own data" (README) in their published layouts, from the shared Human3.6M motion.

A stand-in for what a researcher brings: a real rig and a 2D detector's output. The rig is the four real
Human3.6M cameras of S9; the "detector" is the ground truth projected through them with 2 px Gaussian noise, and
missed detections (view 1 misses frames 30-39, views 2 and 3 frames 60-64 of the recording). Written to --out:

* ``rig.yaml``: the calibration as ``cv2.FileStorage`` writes it (``cam_<id>: {K, dist, R, t, image_size}``, the
  Human3.6M lens in OpenCV's Brown-Conrady order, t in mm);
* ``cam<v>.json``: one COCO keypoint file per view (COCO-17 keypoints, ``score``; a missed frame has no
  annotation) for the first ``--frames`` frames of S9 Walking_1;
* ``mocap.npy``: that recording's 3D ground truth (T, 17, 3) mm, world frame of the rig;
* ``hrnet_64x48.h5``: mmpose-style COCO-17 heatmaps, 64 high x 48 wide, one HDF5 group per sequence of
  ``dwbench prepare motion --subjects S9 --max-frames FRAMES`` (Gaussians of sigma 2 px at the noisy joints,
  in a 3:4 box around the projected joints), with the image -> heatmap affine and the channel names.

    .venv/bin/python examples/own_data.py --out runs/own            # then the README's commands
"""

from __future__ import annotations

import json
from pathlib import Path

import click
import cv2
import h5py
import numpy as np

from dwbench.data.motion import motion_sequences
from dwbench.data.specs import skeleton
from dwbench.geometry.camera import project

MOTION = Path(__file__).resolve().parents[2] / "shared" / "data" / "h36m_motion"
COCO = ["nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder", "left_elbow",
        "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
        "right_ankle"]
H36M = skeleton("h36m17").names
# where a COCO keypoint sits on the h36m17 skeleton: the face points on the head, the nose on neck_nose
COCO_AT = [H36M.index(n) for n in ["neck_nose", "head", "head", "head", "head", "l_shoulder", "r_shoulder",
                                    "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_hip", "r_hip", "l_knee", "r_knee",
                                    "l_ankle", "r_ankle"]]


def detections(cam, gt3d: np.ndarray, rng) -> np.ndarray:
    """(T, 17, 2) COCO-17 px: the projected ground truth with 2 px noise."""
    uv = project(cam, gt3d)[:, COCO_AT]
    return uv + rng.normal(0.0, 2.0, uv.shape)


def write_rig(path: Path, cams) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for c in cams:
        k1, k2, k3, a, b = c.dist                      # the Human3.6M order -> OpenCV's (k1, k2, p1, p2, k3)
        fs.startWriteStruct(f"cam_{c.name}", cv2.FileNode_MAP)
        fs.write("K", c.K)
        fs.write("dist", np.array([[k1, k2, b, a, k3]]))
        fs.write("R", c.R)
        fs.write("t", c.t.reshape(3, 1))
        fs.startWriteStruct("image_size", cv2.FileNode_SEQ)
        for v in c.image_size:
            fs.write("", int(v))
        fs.endWriteStruct()
        fs.endWriteStruct()
    fs.release()


def write_coco(path: Path, uv: np.ndarray, missed: np.ndarray) -> None:
    images, anns = [], []
    for t in range(uv.shape[0]):
        images.append({"id": t, "file_name": f"frame_{t:06d}.jpg"})
        if not missed[t]:
            kp = np.concatenate([uv[t], np.full((17, 1), 2.0)], axis=1)
            anns.append({"id": len(anns), "image_id": t, "category_id": 1, "keypoints": kp.ravel().round(2).tolist(),
                         "score": 0.9, "num_keypoints": 17})
    cats = [{"id": 1, "name": "person", "keypoints": COCO}]
    path.write_text(json.dumps({"images": images, "annotations": anns, "categories": cats}))


def heatmaps_of(uv: np.ndarray, H: int = 64, W: int = 48, sigma: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """COCO-17 Gaussians (T, 17, H, W) float16 of one view's joints ``uv`` (T, 17, 2) px, in a 3:4 box around
    them, and the image -> heatmap affine (T, 2, 3)."""
    lo, hi = uv.min(axis=1), uv.max(axis=1)
    centre = (lo + hi) / 2
    height = np.maximum(hi[:, 1] - lo[:, 1], (hi[:, 0] - lo[:, 0]) * H / W) * 1.25      # image px
    s = H / height                                                                        # heatmap px per image px
    A = np.zeros((uv.shape[0], 2, 3))
    A[:, 0, 0] = A[:, 1, 1] = s
    A[:, 0, 2] = (W - 1) / 2 - s * centre[:, 0]
    A[:, 1, 2] = (H - 1) / 2 - s * centre[:, 1]
    p = np.einsum("tij,tkj->tki", A[:, :, :2], uv) + A[:, None, :, 2]                    # (T, 17, 2) heatmap px
    x, y = np.arange(W), np.arange(H)
    gx = np.exp(-(x[None, None] - p[..., :1]) ** 2 / (2 * sigma ** 2))                   # (T, 17, W)
    gy = np.exp(-(y[None, None] - p[..., 1:]) ** 2 / (2 * sigma ** 2))                   # (T, 17, H)
    return (gy[..., :, None] * gx[..., None, :]).astype(np.float16), A.astype(np.float32)


@click.command()
@click.option("--out", type=click.Path(path_type=Path), required=True, help="folder to write the files to")
@click.option("--frames", type=click.IntRange(70, 500), default=120, show_default=True,
              help="frames of the recording, and of each sequence of the heatmap file")
@click.option("--motion", type=click.Path(path_type=Path), default=MOTION, show_default=True)
def main(out: Path, frames: int, motion: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    seqs = list(motion_sequences(motion, ["S9"], max_frames=frames))
    rec = next(s for s in seqs if s.name == "S9/Walking_1")
    write_rig(out / "rig.yaml", rec.cameras)
    missed = np.zeros((4, rec.n_frames), bool)
    missed[1, 30:40] = True
    missed[2:4, 60:65] = True
    for v, cam in enumerate(rec.cameras):
        write_coco(out / f"cam{v}.json", detections(cam, rec.gt3d, rng), missed[v])
    np.save(out / "mocap.npy", rec.gt3d.astype(np.float64))
    with h5py.File(out / "hrnet_64x48.h5", "w") as f:
        f.attrs["joints"] = COCO
        for s in seqs:
            per_view = [heatmaps_of(detections(cam, s.gt3d, rng)) for cam in s.cameras]
            g = f.create_group(s.name)
            g.create_dataset("heatmaps", data=np.stack([h for h, _ in per_view]), compression="lzf")
            g.create_dataset("affine", data=np.stack([a for _, a in per_view]))
    click.echo(f"wrote rig.yaml, cam0-3.json, mocap.npy ({rec.name}, {rec.n_frames} frames) and hrnet_64x48.h5 "
               f"({len(seqs)} sequences) to {out}")


if __name__ == "__main__":
    main()
