"""Frames per second of `omninav map` (the memory factor over a recorded sequence) at 640 x 480, against the
paper's 0.30 s per frame for the scene-memory update (its runtime table).

    python benchmarks/map_fps.py [--frames N] [--width 640 --height 480] [--out FOLDER]
                                 [--write-embeddings FILE | --embeddings FILE]

The sequence: an analytic room (`analytic.render`: a floor, four walls, a table, a sofa, a cabinet and
eight small objects on them) seen by a camera walking a circle and turning, perfect depth, one label per
box; written as an NPZ sequence (`data.write_npz`) and read back, so the timing is the command's path:
reading and decoding the frame, the label detector, the caption embeddings (a cached encoder after the
first frame), the jitted `memory.update` (one compiled program), and the per-frame history record.
Stages are timed per frame after a warm-up of 2 frames (the first holds the compile, reported apart);
`memory.update` is timed with `block_until_ready`. MemoryConfig: 64 instance slots, 256 points each,
65,536 voxels of 5 cm, 16 detections a frame, a 12 m x 12 m world box.

The GPU machine's image has no MiniLM (and its 83 MB wheel is over what a device call carries): run
`--write-embeddings FILE` here (it encodes the room's captions with MiniLM and exits), carry FILE, and run
`--embeddings FILE` there: the encoder then looks the texts up (a text not in the file is an error). The
timing is the same either way: the encoder caches each text after its first frame.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from omninav_jax import analytic, geometry, memory
from omninav_jax.data import detectors, frames, mapping, open_sequence, write_npz
from omninav_jax.memory.params import MemoryConfig, MemoryParams
from omninav_jax.types import Camera
from omninav_jax.text import vocabulary

PAPER_S_PER_FRAME = 0.30
BOXES = (  # (category, lo, hi): a 6 m x 5 m room around the origin
    ("floor", (-3.0, -2.5, -0.05), (3.0, 2.5, 0.0)), ("wall", (-3.1, -2.5, 0.0), (-3.0, 2.5, 2.5)),
    ("wall", (3.0, -2.5, 0.0), (3.1, 2.5, 2.5)), ("wall", (-3.0, -2.6, 0.0), (3.0, -2.5, 2.5)),
    ("wall", (-3.0, 2.5, 0.0), (3.0, 2.6, 2.5)), ("table", (0.8, -0.6, 0.0), (1.8, 0.4, 0.75)),
    ("sofa", (-2.8, -1.0, 0.0), (-2.0, 1.2, 0.85)), ("cabinet", (-0.5, 2.0, 0.0), (0.7, 2.5, 0.9)),
    ("mug", (1.0, -0.4, 0.75), (1.1, -0.3, 0.85)), ("bowl", (1.3, -0.2, 0.75), (1.5, 0.0, 0.82)),
    ("book", (1.5, 0.1, 0.75), (1.75, 0.3, 0.8)), ("laptop", (0.9, 0.0, 0.75), (1.25, 0.3, 0.77)),
    ("pillow", (-2.7, -0.6, 0.85), (-2.3, -0.2, 1.0)), ("remote", (-2.6, 0.5, 0.85), (-2.45, 0.6, 0.88)),
    ("vase", (0.0, 2.1, 0.9), (0.15, 2.25, 1.2)), ("plant", (0.4, 2.1, 0.9), (0.6, 2.3, 1.3)),
)
DETECTED = [i for i, (c, _, _) in enumerate(BOXES) if c not in ("floor", "wall")]


def sequence_frames(n: int, camera: Camera) -> list[frames.RGBDFrame]:
    """n frames of the room from a camera walking a 1.2 m circle, looking outward, 1.2 m high."""
    lo = jnp.asarray([b[1] for b in BOXES], jnp.float32)
    hi = jnp.asarray([b[2] for b in BOXES], jnp.float32)
    render = jax.jit(lambda pose: analytic.render(camera, pose, lo, hi, jnp.ones(len(BOXES), bool)))
    out = []
    for i in range(n):
        a = 2 * np.pi * i / n
        pose = geometry.camera_pose_from_base(1.2 * np.cos(a) - 0.3, 1.2 * np.sin(a), a + 0.6, 1.2, 0.35)
        depth, ids = (np.asarray(x) for x in render(pose))
        label = np.where(np.isin(ids, DETECTED), ids + 1, 0).astype(np.int32)
        rgb = np.stack([(ids * 37) % 255, (ids * 91) % 255, (ids * 13) % 255], -1).astype(np.uint8)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = np.asarray(pose.rot, np.float64), np.asarray(pose.trans, np.float64)
        out.append(frames.RGBDFrame(index=i, timestamp=i / 30.0, rgb=rgb, depth=np.where(depth > 0, depth, 0)
                                    .astype(np.float32), pose=T, labels=label, source=f"frame {i}"))
    return out


def lookup_encoder(path):
    """An encoder (list[str] -> [n, E]) reading the embeddings `--write-embeddings` saved in `path`; a text
    not in the file (or no such file) stops the benchmark with one line."""
    if not Path(path).is_file():
        raise SystemExit(f"{path}: no such embeddings file (write it with --write-embeddings)")
    with np.load(path) as z:
        table = dict(zip(z["texts"].tolist(), z["embeddings"]))

    def encode(batch):
        missing = [t for t in batch if t not in table]
        if missing:
            raise SystemExit(f"{path}: no embedding for {missing[0]!r} (rewrite it with --write-embeddings)")
        return np.stack([table[t] for t in batch])
    return encode


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--out", default=None, help="folder for the NPZ sequence (default: a temporary one)")
    ap.add_argument("--write-embeddings", default=None, metavar="FILE",
                    help="encode the room's caption texts with MiniLM into FILE (.npz) and exit")
    ap.add_argument("--embeddings", default=None, metavar="FILE",
                    help="read caption embeddings from FILE (written by --write-embeddings) instead of MiniLM")
    a = ap.parse_args(argv)
    texts = sorted({detectors.embedding_text(vocabulary.category_id(BOXES[i][0]), BOXES[i][0].replace("_", " "))
                    for i in DETECTED})
    if a.write_embeddings:
        e = detectors.CaptionEncoder()(texts)
        np.savez(a.write_embeddings, texts=np.asarray(texts), embeddings=e)
        print(f"wrote {a.write_embeddings}: {len(texts)} texts x {e.shape[1]}")
        return None
    encode = lookup_encoder(a.embeddings) if a.embeddings else None
    intr = frames.Intrinsics(fx=a.width / 2 / np.tan(np.radians(79 / 2)), fy=a.width / 2 / np.tan(np.radians(79 / 2)),
                             cx=a.width / 2, cy=a.height / 2, width=a.width, height=a.height)
    camera = mapping.camera_of(intr, 0.3, 6.0)
    labels = {i + 1: frames.LabelInfo(BOXES[i][0], BOXES[i][0].replace("_", " ")) for i in DETECTED}
    assert all(vocabulary.category_id(BOXES[i][0]) >= 0 for i in DETECTED)
    config = MemoryConfig(max_instances=64, max_points=256, max_voxels=65536, max_new_per_frame=16,
                          voxel_size=0.05, world_origin=(-6.0, -6.0, -0.5), world_extent=(12.0, 12.0, 3.5))
    params = MemoryParams()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(a.out or tmp) / "room.npz"
        t0 = time.perf_counter()
        write_npz(path, sequence_frames(a.frames, camera), intr, labels, overwrite=True)
        t_make = time.perf_counter() - t0
        seq = open_sequence(path)
        det, enc = detectors.LabelDetector(config.max_new_per_frame), detectors.CaptionEncoder(encode)
        state = memory.init(config)
        key = jax.random.PRNGKey(0)
        times = {k: [] for k in ("read", "detect", "embed", "update")}
        t_first = None
        for i in range(len(seq)):
            t = [time.perf_counter()]
            frame = seq.read(i)
            t.append(time.perf_counter())
            fd = det(frame, seq.labels)
            t.append(time.perf_counter())
            depth, k = mapping.frame_inputs(frame, camera, key)
            dets = detectors.to_detections(fd, enc, config.embed_dim)
            jax.block_until_ready(dets)
            t.append(time.perf_counter())
            state, info = mapping.update_step(state, depth, dets, k, params, config)
            jax.block_until_ready(state)
            t.append(time.perf_counter())
            if i == 0:
                t_first = t[-1] - t[0]
            if i >= 2:
                for name, d in zip(times, np.diff(t)):
                    times[name].append(d)
    per = {k: float(np.median(v)) for k, v in times.items()}
    total = sum(per.values())
    dev = jax.devices()[0]
    n_inst = int(np.asarray(state.objects.instances.valid).sum())
    print(f"{a.frames} frames {a.width}x{a.height} on {dev.platform} ({dev.device_kind}); sequence made in "
          f"{t_make:.1f} s; first frame (compile) {t_first:.1f} s; {n_inst} instances, overflow "
          f"{bool(state.overflow)}")
    print("median s per frame: " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in per.items())
          + f"; total {total * 1e3:.1f} ms = {1 / total:.1f} frames/s (paper: {PAPER_S_PER_FRAME} s per frame, "
          f"{1 / PAPER_S_PER_FRAME:.1f} frames/s)")
    return per


if __name__ == "__main__":
    main()
