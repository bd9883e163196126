"""The sampler's training data, prepared once from a dataset folder (:func:`prepare_data`).

For every finished unit of the dataset: its kept grasps that pass the training filter (the smooth labels of
simulated shards, the optimiser's validity of unsimulated ones), ``views_per_unit`` depth observations of the unit's
object (:func:`~ifg_warp.sampler.observations.observe`, each seeded by the unit id and the view number), each cloud
centred on itself (:func:`~ifg_warp.sampler.observations.centre_cloud`) and encoded as BPS features. A scene
unit's views are the target's world-frame clouds of :func:`~ifg_warp.sampler.observations.observe_scene` (the
neighbours occlude) and its grasps move to the world frame by the target's pose. A training
sample is a grasp and one of its unit's views; its wrist position moves into that view's centred frame. With
``TrainCfg.yaw_augmentation`` each view sees the object turned about +z by its own yaw (:func:`view_yaw`), and the
grasps of that view turn with it (:func:`turn_raw`).

The arrays are cached in the training folder (``data-<key>.npz``, written atomically), keyed by the dataset's
manifest and the settings that decide them, so a rerun or a resumed run does not prepare them again.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class TrainError(ValueError):
    """Training that cannot run: no dataset, nothing left after the filter, a folder of another config."""


@dataclass
class TrainingData:
    """Grasps and observations of a dataset, ready to train on.

    Attributes:
        hand: the hand of the grasps.
        joint_names: (J,) joint names, the order of the joint columns.
        raw: (N, D) float64 un-normalised grasp vectors (:meth:`GraspCodec.raw`) with the wrist position in the
            **object frame** [m] (a scene unit's: the world frame).
        unit: (N,) int64 the unit (row of ``centres`` / ``feats``) of each grasp.
        centres: (U, V, 3) float64 centre of each view's cloud in the object frame [m].
        feats: (U, V, n_bps) float32 BPS features of each view's centred cloud [m].
        n_views: (U,) int64 usable views of each unit (the first ``n_views[u]`` of axis V; a view that saw nothing
            is left out).
        unit_ids: (U,) the units' ids.
        key: the cache key (the dataset's manifest and the data settings).
        prompts: (U,) the units' prompts (the part each unit's grasps hold).
        yaws: (U, V) float64 the yaw [rad] about +z each view's cloud (and its grasps) is turned by (zeros without
            ``TrainCfg.yaw_augmentation``).
    """

    hand: str
    joint_names: list
    raw: np.ndarray
    unit: np.ndarray
    centres: np.ndarray
    feats: np.ndarray
    n_views: np.ndarray
    unit_ids: list
    key: str
    prompts: list = None
    yaws: np.ndarray = None

    def __post_init__(self) -> None:
        if self.prompts is None:
            self.prompts = [""] * len(self.unit_ids)
        if self.yaws is None:
            self.yaws = np.zeros(self.centres.shape[:2])

    def __len__(self) -> int:
        return int(len(self.raw))

    def view_vectors(self) -> np.ndarray:
        """Every (grasp, usable view) pair's vector in the view's centred frame: (sum of views, D), the statistics
        a codec is fitted on."""
        out = []
        for u in range(len(self.unit_ids)):
            g = self.raw[self.unit == u]
            for v in range(int(self.n_views[u])):
                x = turn_raw(g, self.yaws[u, v])
                x[:, :3] -= self.centres[u, v]
                out.append(x)
        return np.concatenate(out)


def view_seed(unit_id: str, view: int) -> int:
    """The observation seed of view ``view`` of a unit (the same on every machine)."""
    return int(np.random.SeedSequence((int(unit_id, 16), int(view))).generate_state(1, np.uint64)[0])


def view_yaw(unit_id: str, view: int) -> float:
    """The yaw [rad, in [0, 2 pi)] view ``view`` of a unit is turned by under ``TrainCfg.yaw_augmentation``."""
    return float(np.random.default_rng((int(unit_id, 16), int(view), 1)).uniform(0.0, 2.0 * np.pi))


def yaw_matrix(yaw: float) -> np.ndarray:
    """(3, 3) rotation by ``yaw`` [rad] about +z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def turn_raw(raw: np.ndarray, yaw) -> np.ndarray:
    """Grasp vectors (B, D) (:meth:`GraspCodec.raw` layout: position, the rotation's first two columns, joints) of
    grasps turned about +z by ``yaw`` [rad] (a number or (B,)); a copy."""
    raw = np.array(raw, np.float64)
    yaw = np.broadcast_to(np.asarray(yaw, np.float64), (len(raw),))
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    for k in (0, 3, 6):
        x, y = raw[:, k].copy(), raw[:, k + 1].copy()
        raw[:, k:k + 1] = c * x[:, None] - s * y[:, None]
        raw[:, k + 1:k + 2] = s * x[:, None] + c * y[:, None]
    return raw


def data_key(cfg, manifest_bytes: bytes) -> str:
    """16 hex digits of SHA-256 over the manifest and the settings that decide the training data."""
    keys = ("min_label", "valid_only", "views_per_unit", "observation", "bps", "pregrasp", "yaw_augmentation")
    d = {k: cfg.to_dict()[k] for k in keys}
    if not d["yaw_augmentation"]:  # added later: off, the keys of earlier training folders stay valid
        del d["yaw_augmentation"]
    h = hashlib.sha256(manifest_bytes)
    h.update(json.dumps(d, sort_keys=True).encode())
    return h.hexdigest()[:16]


def grasp_filter(shard, cfg, where: str) -> np.ndarray:
    """(N,) bool: the shard's grasps that pass the training filter (labels of every task in ``cfg.min_label`` when
    simulated, else validity when ``cfg.valid_only``)."""
    n = len(shard)
    if shard.attrs.get("evaluated"):
        tasks = list(shard.attrs.get("tasks", []))
        label = np.asarray(shard.arrays["eval/label"], np.float64).reshape(n, len(tasks))
        keep = np.ones(n, bool)
        for task, lo in cfg.min_label.items():
            if task not in tasks:
                raise TrainError(f"TrainCfg.min_label filters on the task {task!r}, but {where} simulated only "
                                 f"{tasks}: set min_label to tasks of the dataset")
            keep &= label[:, tasks.index(task)] >= lo - 1e-12
        return keep
    if cfg.valid_only:
        return np.asarray(shard.arrays["valid"], bool).reshape(n)
    return np.ones(n, bool)


def prepare_data(cfg, bps, *, warp_device=None, progress: bool = False) -> TrainingData:
    """The training data of ``cfg.dataset`` (see the module docstring): read from the cache in ``cfg.out`` when it
    holds this key, else prepared and cached."""
    from tqdm.auto import tqdm

    from ..dataset import Manifest, ManifestError, ShardError, Unit, read_shard
    from ..dataset.scene_units import is_scene_unit, load_unit_scene
    from ..dataset.work import load_unit_object
    from .model import GraspCodec
    from .observations import centre_cloud, observe, observe_scene

    folder = Path(cfg.dataset)
    mpath = folder / "manifest.json"
    if not mpath.is_file():
        raise TrainError(f"dataset folder {str(folder)!r} holds no manifest.json: give a folder that "
                         "`ifg-warp dataset` built")
    manifest_bytes = mpath.read_bytes()
    key = data_key(cfg, manifest_bytes)
    cache = Path(cfg.out) / f"data-{key}.npz"
    if cache.is_file():
        return load_data(cache, key)
    try:
        man = Manifest.load(folder)
    except ManifestError as e:
        raise TrainError(str(e)) from e
    done = [(u, r) for u, r in man.units.items() if r["state"] == "done" and int(r.get("n_grasps", 0)) > 0]

    hand = names = None
    raws, units, centres, feats, counts, ids, prompts, yaws = [], [], [], [], [], [], [], []
    V = cfg.views_per_unit
    for uid, rec in tqdm(done, desc="ifg-warp train: observations", unit="unit", disable=not progress,
                         dynamic_ncols=True):
        where = f"shard {rec['shard']}"
        try:
            shard = read_shard(folder / rec["shard"], uid)
        except ShardError as e:
            raise TrainError(f"dataset {str(folder)!r}: {e}") from e
        keep = grasp_filter(shard, cfg, where)
        if not keep.any():
            continue
        a = shard.arrays
        jn = [str(x) for x in a["joint_names"]]
        if hand is None:
            hand, names = str(shard.attrs["hand"]), jn
        elif (str(shard.attrs["hand"]), jn) != (hand, names):
            raise TrainError(f"{where} holds grasps of the hand {shard.attrs['hand']!r} with joints {jn}, the others "
                             f"{hand!r} with {names}: train on one hand")
        unit = Unit.from_dict(rec["unit"])
        T = np.eye(4)  # the grasps' frame -> the clouds' frame (a scene unit: its target's pose in the world)
        scene = None
        if is_scene_unit(unit):
            _, sm, target = load_unit_scene(unit, warp_device)
            scene, T = (sm, target), sm.poses[sm.index(target)]
        else:
            obj = load_unit_object(unit, warp_device)
        clouds, cs, ys = [], [], []
        for v in range(V):
            o = (observe_scene(*scene, cfg.observation, seed=view_seed(uid, v), device=warp_device) if scene
                 else observe(obj, cfg.observation, seed=view_seed(uid, v), device=warp_device))
            if len(o.points) == 0:
                continue
            yaw = view_yaw(uid, v) if cfg.yaw_augmentation else 0.0
            p, c = centre_cloud(o.points @ yaw_matrix(yaw).T if yaw else o.points)
            clouds.append(p)
            cs.append(c)
            ys.append(yaw)
        if not clouds:
            continue
        codec = GraspCodec(names, pregrasp=cfg.pregrasp)
        wpos = a["wrist_pos"][keep] @ T[:3, :3].T + T[:3, 3]
        wrot = np.einsum("ij,bjk->bik", T[:3, :3], a["wrist_rot"][keep])
        raws.append(codec.raw(wpos, wrot, a["grasp_q"][keep], a["pregrasp_q"][keep] if cfg.pregrasp else None))
        units.append(np.full(int(keep.sum()), len(ids), np.int64))
        f = np.zeros((V, bps.n_points), np.float32)
        f[:len(clouds)] = bps.encode(clouds, device=warp_device).dist
        c = np.zeros((V, 3))
        c[:len(cs)] = cs
        feats.append(f)
        centres.append(c)
        y = np.zeros(V)
        y[:len(ys)] = ys
        yaws.append(y)
        counts.append(len(clouds))
        ids.append(uid)
        prompts.append(str(rec["unit"].get("prompt", "")))
    if not raws:
        what = (f"min_label {dict(cfg.min_label)} (simulated shards) / valid_only={cfg.valid_only} (unsimulated ones)")
        raise TrainError(f"dataset {str(folder)!r}: no grasp to train on ({len(done)} finished units with grasps; "
                         f"none passes the filter {what}, or no view saw the object)")
    data = TrainingData(hand=hand, joint_names=names, raw=np.concatenate(raws), unit=np.concatenate(units),
                        centres=np.stack(centres), feats=np.stack(feats), n_views=np.array(counts, np.int64),
                        unit_ids=ids, key=key, prompts=prompts, yaws=np.stack(yaws))
    save_data(cache, data)
    return data


def save_data(path: Path, data: TrainingData) -> Path:
    """Write the prepared arrays to ``path`` atomically (a temporary file, then ``os.replace``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    meta = json.dumps({"hand": data.hand, "joint_names": data.joint_names, "unit_ids": data.unit_ids,
                       "key": data.key, "prompts": data.prompts})
    try:
        with open(tmp, "wb") as f:
            np.savez(f, raw=data.raw, unit=data.unit, centres=data.centres, feats=data.feats, n_views=data.n_views,
                     yaws=data.yaws, meta=np.array(meta))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def load_data(path: Path, key: str) -> TrainingData:
    """The arrays :func:`save_data` wrote; a :class:`TrainError` when the file is unreadable or of another key."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrs = {k: z[k] for k in ("raw", "unit", "centres", "feats", "n_views") + (("yaws",) if "yaws" in z else ())}
    except Exception as e:
        raise TrainError(f"the cached training data {str(path)!r} cannot be read ({type(e).__name__}: {e}): "
                         "delete it to prepare the data again") from e
    if meta.get("key") != key:
        raise TrainError(f"the cached training data {str(path)!r} belongs to key {meta.get('key')!r}, not {key!r}")
    return TrainingData(hand=meta["hand"], joint_names=list(meta["joint_names"]), unit_ids=list(meta["unit_ids"]),
                        key=key, prompts=meta.get("prompts"), **arrs)
