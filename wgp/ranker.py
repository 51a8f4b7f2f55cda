"""Rank grasps on a user's own poses: the best grasps for a pick and a place, and where to place (`wgp rank`).

A `Ranker` holds a trained model (`wgp.train.load_model`), the grasp set and scene of the dataset it was trained
on, and that dataset's pedestals, support faces and spins. Poses are (7,) or (Q, 7) numpy vectors
[x, y, z, qx, qy, qz, qw] in the world frame W (m, unit quaternions):

    ranker = Ranker("runs/main")
    r = ranker.rank(T_W_Oi, T_W_Of, k=3)          # one query, or (Q, 7) arrays of many
    r.grasp_id[0], r.score[0], r.warnings[0]      # (k,) ids, (k,) scores, notes on the training range
    best = ranker.choose(T_W_Oi, targets, k=3)     # (target, grasp) pairs ranked jointly over (T, 7) targets

A pose must rest on a side face (±X, ±Y: the pool keeps three grasp faces, as in the paper's trials) of a
pedestal of the scene, at its resting height; anything else is an `InputError`. A pose the scene allows but
the training data never held (another pedestal, support face or spin, or off the pedestal centre) is
ranked, and its `warnings` say so: the model is extrapolating there.
"""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import RunConfig, run_config_from_dict
from .dataset import MANIFEST_NAME, read_manifest
from .runs import file_sha256
from .episodes import episode_spins, select_grasps
from .errors import InputError
from .grasps import generate_grasps
from .ranking import RANKINGS, combine_scores, rank_pool_diverse, rank_pools, surviving_pool
from .scene import FACE_NORMALS, FACES, SIDE_SUPPORTS, build_scene, support_quat
from .transforms import check_poses, quat_conj, quat_mul, quat_to_matrix

__all__ = ["Ranking", "Ranker", "rank", "read_queries", "read_targets", "parse_pose", "REST_TILT", "REST_HEIGHT", "CENTRE_OFFSET",
           "SPIN_TOL"]

REST_TILT = math.radians(2.0)
"""Most angle (rad) between the support face's normal and straight down for a pose to rest on that face."""
REST_HEIGHT = 0.01
"""Most distance (m) between a pose's z and its resting height on the pedestal under it."""
CENTRE_OFFSET = 0.01
"""Distance (m) from the pedestal centre beyond which a pose is off the training data's positions (a warning)."""
SPIN_TOL = math.radians(5.0)
"""Distance (rad) from every training spin beyond which a spin is off the training data (a warning)."""


@dataclass(frozen=True)
class Ranking:
    """The top k grasps of Q queries, best first.

    Attributes:
        grasp_id: (Q, k) int64 stable ids of the dataset's grasp set (`wgp.grasps`).
        grasp_face: (Q, k) int face 0..5 (+X, -X, +Y, -Y, +Z, -Z) of each grasp.
        T_O_G: (Q, k, 7) tool pose in the object frame.
        p_ik, p_col, score: (Q, k) the two heads' probabilities (1 = feasible / collision-free) and their
            combination by the ranker's rule.
        target: (Q, k) int64 index of each pair's target (`Ranker.choose`); the query's own place otherwise.
        T_W_Oi, T_W_Of: (Q, 7) and (Q, k, 7) the pick pose and the place pose of each pair.
        support_face_i, support_face_f: (Q,) and (Q, k) int faces the object rests on.
        pedestal_i, pedestal_f: (Q,) and (Q, k) int pedestals under the object.
        spin_i, spin_f: (Q,) and (Q, k) spins (rad, [0, 2π)) about world +Z from the support face's rest pose.
        warnings: Q tuples of one-line notes where a query lies outside the training data's range.
    """

    grasp_id: np.ndarray
    grasp_face: np.ndarray
    T_O_G: np.ndarray
    p_ik: np.ndarray
    p_col: np.ndarray
    score: np.ndarray
    target: np.ndarray
    T_W_Oi: np.ndarray
    T_W_Of: np.ndarray
    support_face_i: np.ndarray
    support_face_f: np.ndarray
    pedestal_i: np.ndarray
    pedestal_f: np.ndarray
    spin_i: np.ndarray
    spin_f: np.ndarray
    warnings: tuple

    def __len__(self) -> int:
        return len(self.grasp_id)

    def records(self) -> list[dict]:
        """One JSON-ready dict per query: its poses, warnings and ranked grasps."""
        out = []
        for q in range(len(self)):
            grasps = [{"rank": j + 1, "grasp_id": int(self.grasp_id[q, j]), "face": FACES[self.grasp_face[q, j]],
                       "p_ik": float(self.p_ik[q, j]), "p_col": float(self.p_col[q, j]), "score": float(self.score[q, j]),
                       "target": int(self.target[q, j]), "T_W_Of": self.T_W_Of[q, j].tolist(),
                       "pedestal_f": int(self.pedestal_f[q, j]), "support_face_f": FACES[self.support_face_f[q, j]],
                       "spin_f_deg": math.degrees(self.spin_f[q, j]), "T_O_G": self.T_O_G[q, j].tolist()}
                      for j in range(self.grasp_id.shape[1])]
            out.append({"query": q, "T_W_Oi": self.T_W_Oi[q].tolist(), "pedestal_i": int(self.pedestal_i[q]),
                        "support_face_i": FACES[self.support_face_i[q]], "spin_i_deg": math.degrees(self.spin_i[q]),
                        "warnings": list(self.warnings[q]), "grasps": grasps})
        return out


class Ranker:
    """A loaded model with its dataset's grasps and scene; ranks grasps for user poses (module docstring).

    Args:
        ckpt: a trained run directory (`wgp train --out`).
        data: its label dataset (default: the path stored in the run); only the manifest is read, and it must be
            the one the model was trained on.
        rule: how the two heads combine (`wgp.ranking.RULES`; the product by default).
    """

    def __init__(self, ckpt, *, data=None, rule: str = "product"):
        from .train import load_model

        model, info = load_model(ckpt)
        if data is None and not (Path(info["dataset"]["path"]) / MANIFEST_NAME).is_file():
            raise InputError(f"the dataset {ckpt} was trained on, {info['dataset']['path']} (as run.json records it), is not "
                             "found from here; pass its folder as data (--data)")
        data = Path(data if data is not None else info["dataset"]["path"])
        manifest = read_manifest(data)
        if file_sha256(data / MANIFEST_NAME) != info["dataset"]["manifest_sha256"]:
            raise InputError(f"{ckpt} was trained on another dataset ({info['dataset']['path']}), not {data}")
        self._setup(model, info, run_config_from_dict(manifest["config"]), rule)

    @classmethod
    def from_model(cls, model, info: dict, config: RunConfig, *, rule: str = "product") -> "Ranker":
        """A Ranker of an already loaded model (`wgp.train.load_model`) and its dataset's RunConfig."""
        ranker = cls.__new__(cls)
        ranker._setup(model, info, config, rule)
        return ranker

    def _setup(self, model, info: dict, config: RunConfig, rule: str) -> None:
        combine_scores([1.0], [1.0], rule=rule)  # an unknown rule fails here, not at the first query
        self.model, self.info, self.rule = model, info, rule
        self.scene = build_scene(config.scene)
        grasps = generate_grasps(config.grasps, self.scene.cuboid_size)
        self.grasps = grasps.take(select_grasps(grasps, config.episodes))
        e = config.episodes
        self._pedestals = np.asarray(e.pedestals or range(self.scene.pedestal_count), np.int64)
        self._supports = e.support_faces
        self._trained_pedestal = np.isin(np.arange(self.scene.pedestal_count), self._pedestals)  # (P,) lookups
        self._trained_support = np.isin(np.arange(6), self._supports)  # (6,)
        self._spins = {role: dict(zip(e.support_faces, episode_spins(e, seed=config.seed, role=role)))
                       for role in ("pick", "place")}

    def pose(self, pedestal: int, support_face: int, spin: float) -> np.ndarray:
        """(7,) pose of the object resting on `pedestal` (index), `support_face` (0..5) at `spin` (rad)."""
        return self.scene.object_pose(np.int64(pedestal), np.int64(support_face), float(spin))

    def resting(self, name: str, poses) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Check that (n, 7) `poses` rest on a side face of a pedestal: (poses (n, 7), support face (n,), pedestal
        (n,)). InputError, one line naming the first bad pose, otherwise."""
        T = check_poses(name, poses).reshape(-1, 7)
        down = (quat_to_matrix(T[:, 3:]) @ FACE_NORMALS.T)[:, 2, :]  # (n, 6) world z of each face normal
        face = np.argmin(down, axis=1)
        tilt = np.arccos(np.clip(-down[np.arange(len(T)), face], -1.0, 1.0))
        pedestal = self._pedestal_under(T[:, :2])
        rest_z = self.scene.pedestal_centers[pedestal, 2] + 0.5 * self.scene.cuboid_size[face // 2]
        x0, x1, y0, y1 = self.scene.workspace
        x, y, z = T[:, 0], T[:, 1], T[:, 2]
        checks = (
            (~((x0 <= x) & (x <= x1) & (y0 <= y) & (y <= y1)),
             lambda r: f"at (x, y) = ({x[r]:.3f}, {y[r]:.3f}) m is outside the workspace x in [{x0:g}, {x1:g}], "
                       f"y in [{y0:g}, {y1:g}] m"),
            (pedestal < 0, lambda r: f"at (x, y) = ({x[r]:.3f}, {y[r]:.3f}) m is over no pedestal (the cells under the "
                                     "robot base have none)"),
            (tilt > REST_TILT, lambda r: f"does not rest on a face: its lowest face is {math.degrees(tilt[r]):.1f} deg "
                                         f"from straight down (at most {math.degrees(REST_TILT):g} deg)"),
            (~_SIDE[face],
             lambda r: f"rests on {FACES[face[r]]}: every grasp of its pool would close vertically with the lower finger "
                       f"in the pedestal; the supports allowed are {', '.join(FACES[f] for f in SIDE_SUPPORTS)}"),
            (np.abs(z - rest_z) > REST_HEIGHT,
             lambda r: f"z = {z[r]:.4f} m does not rest on pedestal {pedestal[r]}: on {FACES[face[r]]} the resting "
                       f"height is {rest_z[r]:.4f} m (within {REST_HEIGHT * 100:g} cm)"),
        )
        for bad, message in checks:
            if bad.any():
                r = int(np.flatnonzero(bad)[0])
                raise InputError(f"{name}[{r}] {message(r)}" if len(T) > 1 else f"{name} {message(r)}")
        return T, face, pedestal

    def _pedestal_under(self, xy: np.ndarray) -> np.ndarray:
        """(n,) index of the pedestal whose top holds each (n, 2) point (m), or -1."""
        c, h = self.scene.pedestal_centers[:, :2], self.scene.pedestal_half_extents[:, :2]
        inside = np.all(np.abs(xy[:, None, :] - c[None]) <= h[None] + 1e-9, axis=2)  # (n, P)
        return np.where(inside.any(axis=1), np.argmax(inside, axis=1), -1)

    def _notes(self, role: str, T: np.ndarray, face: np.ndarray, pedestal: np.ndarray) -> list[list[str]]:
        """Per pose of the (n, 7) resting `T`, where it lies outside the training data (pedestals, supports, spins)."""
        off = np.linalg.norm(T[:, :2] - self.scene.pedestal_centers[pedestal, :2], axis=1)
        spin = _spin(T[:, 3:], face)
        gap = np.full(len(T), np.inf)  # to the nearest training spin of the pose's support face (rad)
        for f, spins in self._spins[role].items():
            on = face == f
            gap[on] = np.abs(np.angle(np.exp(1j * (spin[on, None] - spins[None])))).min(axis=1)
        checks = (
            (~self._trained_pedestal[pedestal],
             lambda r: f"pedestal {pedestal[r]} is not in the training data (it held {', '.join(map(str, self._pedestals))})"),
            (off > CENTRE_OFFSET, lambda r: f"{off[r] * 100:.1f} cm from the centre of pedestal {pedestal[r]} (the "
                                            "training poses are at pedestal centres)"),
            (~self._trained_support[face],
             lambda r: f"support face {FACES[face[r]]} is not in the training data (it held "
                       f"{', '.join(FACES[f] for f in self._supports)})"),
            (self._trained_support[face] & (gap > SPIN_TOL),
             lambda r: f"spin {math.degrees(spin[r]):.1f} deg on {FACES[face[r]]} is not within "
                       f"{math.degrees(SPIN_TOL):g} deg of a training spin "
                       f"({', '.join(f'{math.degrees(a):.0f}' for a in np.sort(self._spins[role][int(face[r])]))} deg)"),
        )
        notes: list[list[str]] = [[] for _ in T]
        for bad, message in checks:
            for r in np.flatnonzero(bad):
                notes[r].append(f"{role}: {message(r)}")
        return notes

    def _scores(self, T_W_Oi: np.ndarray, T_W_Of: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_ik, p_col, score), each (n, G), of every grasp for n (n, 7) pick/place pairs."""
        from .train import score

        n, G = len(T_W_Oi), len(self.grasps)
        p_ik, p_col = score(self.model, self.info, np.repeat(T_W_Oi, G, axis=0), np.tile(self.grasps.T_O_G, (n, 1)),
                            np.repeat(T_W_Of, G, axis=0), np.tile(self.grasps.meta, (n, 1)))
        p_ik, p_col = p_ik.reshape(n, G).astype(np.float64), p_col.reshape(n, G).astype(np.float64)
        return p_ik, p_col, combine_scores(p_ik.ravel(), p_col.ravel(), rule=self.rule).reshape(n, G)

    def _pool(self, face_i: np.ndarray) -> np.ndarray:
        return np.stack([surviving_pool(self.grasps.face, int(f)) for f in face_i])

    def rank(self, T_W_Oi, T_W_Of, k: int = 3, *, rank: str = "top") -> Ranking:
        """The top-k grasps of each pick/place: `T_W_Oi`, `T_W_Of` (7,) or (Q, 7), broadcast against each other.

        `rank`: "top" (the paper's pure top-k) or "diverse" (`wgp.ranking.rank_pool_diverse`: the best grasp of
        each surviving face first).
        """
        if rank not in RANKINGS:
            raise InputError(f"rank must be one of {', '.join(RANKINGS)}, got {rank!r}")
        Oi, face_i, ped_i = self.resting("T_W_Oi", T_W_Oi)
        Of, face_f, ped_f = self.resting("T_W_Of", T_W_Of)
        if len(Oi) != len(Of) and 1 not in (len(Oi), len(Of)):
            raise InputError(f"T_W_Oi and T_W_Of must have the same number of poses (or one of them 1), got {len(Oi)} and {len(Of)}")
        Q = max(len(Oi), len(Of))
        Oi, face_i, ped_i, Of, face_f, ped_f = (np.repeat(a, Q // len(a), axis=0) for a in (Oi, face_i, ped_i, Of, face_f, ped_f))
        notes = [a + b for a, b in zip(self._notes("pick", Oi, face_i, ped_i), self._notes("place", Of, face_f, ped_f))]
        p_ik, p_col, s = self._scores(Oi, Of)
        pool = self._pool(face_i)
        if rank == "top":
            idx = rank_pools(s, pool, k)
        else:
            idx = np.stack([rank_pool_diverse(s[q], self.grasps.face, pool[q], k) for q in range(Q)])
        rows, each = np.arange(Q)[:, None], lambda a: np.repeat(a[:, None], idx.shape[1], axis=1)  # noqa: E731
        return self._ranking(idx, np.zeros_like(idx), p_ik[rows, idx], p_col[rows, idx], s[rows, idx], (Oi, face_i, ped_i),
                             (each(Of), each(face_f), each(ped_f)), notes)

    def choose(self, T_W_Oi, targets, k: int = 3) -> Ranking:
        """Where to place and how to hold: the top-k (target, grasp) pairs of one pick `T_W_Oi` (7,) over the
        admissible `targets` (T, 7), ranked jointly by score (ties: lower target, then lower grasp row). One query."""
        Oi, face_i, ped_i = self.resting("T_W_Oi", T_W_Oi)
        if len(Oi) != 1:
            raise InputError(f"choose takes one pick pose, got {len(Oi)}")
        Of, face_f, ped_f = self.resting("targets", targets)
        T = len(Of)
        notes = self._notes("pick", Oi, face_i, ped_i)
        p_ik, p_col, s = self._scores(np.repeat(Oi, T, axis=0), Of)
        pool = np.broadcast_to(self._pool(face_i), s.shape)
        flat = rank_pools(s.reshape(1, -1), pool.reshape(1, -1), k)[0]  # row-major: lower target first on ties
        target, idx = np.divmod(flat, s.shape[1])
        place_notes = self._notes("place", Of, face_f, ped_f)
        notes[0] += list(dict.fromkeys(n for t in target for n in place_notes[t]))  # the chosen targets', once each
        return self._ranking(idx[None], target[None], p_ik[target, idx][None], p_col[target, idx][None],
                             s[target, idx][None], (Oi, face_i, ped_i), (Of[target][None], face_f[target][None],
                                                                         ped_f[target][None]), notes)

    def _ranking(self, idx, target, p_ik, p_col, s, pick, place, notes) -> Ranking:
        """A Ranking of (Q, k) grasp rows `idx`; pick = (T_W_Oi (Q, 7), face (Q,), pedestal (Q,)), place the same (Q, k)."""
        (Oi, face_i, ped_i), (Of, face_f, ped_f), g = pick, place, self.grasps
        spin_f = _spin(Of.reshape(-1, 7)[:, 3:], face_f.ravel()).reshape(face_f.shape)
        return Ranking(grasp_id=g.grasp_id[idx].astype(np.int64), grasp_face=g.face[idx], T_O_G=g.T_O_G[idx],
                       p_ik=p_ik, p_col=p_col, score=s, target=target.astype(np.int64), T_W_Oi=Oi, T_W_Of=Of,
                       support_face_i=face_i, support_face_f=face_f, pedestal_i=ped_i, pedestal_f=ped_f,
                       spin_i=_spin(Oi[:, 3:], face_i), spin_f=spin_f, warnings=tuple(tuple(n) for n in notes))

    def spin_targets(self, T_W_Of, spins: int) -> np.ndarray:
        """(spins, 7) targets: the pedestal and support face of the place `T_W_Of` (7,) at `spins` evenly spaced spins
        from 0 (the free-spin choice of `choose`)."""
        if isinstance(spins, bool) or not isinstance(spins, (int, np.integer)) or not 1 <= spins <= 360:
            raise InputError(f"spins must be an integer in [1, 360], got {spins!r}")
        Of, face, pedestal = self.resting("T_W_Of", T_W_Of)
        if len(Of) != 1:
            raise InputError(f"spin_targets takes one place pose, got {len(Of)}")
        angles = 2 * math.pi * np.arange(spins) / spins
        return np.stack([self.pose(pedestal[0], face[0], a) for a in angles])


_SIDE = np.isin(np.arange(6), SIDE_SUPPORTS)  # (6,) face -> a side support
_BASE_CONJ = quat_conj(support_quat(np.arange(6), np.zeros(6)))  # (6, 4) inverse rest orientation per face


def _spin(q: np.ndarray, face: np.ndarray) -> np.ndarray:
    """(n,) spin (rad, in [0, 2π)) about world +Z of (n, 4) quaternions resting on (n,) faces (`wgp.scene.support_quat`)."""
    q_spin = quat_mul(q, _BASE_CONJ[face])
    return np.mod(2.0 * np.arctan2(q_spin[:, 2], q_spin[:, 3]), 2 * math.pi)


def rank(ckpt, T_W_Oi, T_W_Of, k: int = 3, *, data=None, rank: str = "top", rule: str = "product") -> Ranking:
    """`Ranker(ckpt, data=data, rule=rule).rank(T_W_Oi, T_W_Of, k, rank=rank)`: load once with `Ranker` to rank often."""
    return Ranker(ckpt, data=data, rule=rule).rank(T_W_Oi, T_W_Of, k, rank=rank)


def parse_pose(text: str, ranker: Ranker | None = None) -> np.ndarray:
    """(7,) pose from "x y z qx qy qz qw" (spaces or commas), or from "PEDESTAL:FACE:SPIN_DEG" (for example
    "16:-X:90") resting on the ranker's scene."""
    text = text.strip()
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3 or parts[1].upper() not in FACES:
            raise InputError(f"pose {text!r} must be PEDESTAL:FACE:SPIN_DEG with FACE one of {', '.join(FACES)}, e.g. 16:-X:90")
        if ranker is None:
            raise InputError(f"pose {text!r} names a pedestal: it needs a ranker's scene")
        try:
            pedestal, spin = int(parts[0]), float(parts[2])
        except ValueError:
            raise InputError(f"pose {text!r} must be PEDESTAL:FACE:SPIN_DEG with an integer pedestal and a spin in degrees") from None
        if not 0 <= pedestal < ranker.scene.pedestal_count or not math.isfinite(spin):
            raise InputError(f"pose {text!r}: the pedestal must be in [0, {ranker.scene.pedestal_count}) and the spin finite")
        return ranker.pose(pedestal, FACES.index(parts[1].upper()), math.radians(spin))
    try:
        values = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        values = []
    if len(values) != 7:
        raise InputError(f"pose {text!r} must be 7 numbers 'x y z qx qy qz qw' (m, unit quaternion) or PEDESTAL:FACE:SPIN_DEG")
    return check_poses("pose", values)


def read_queries(path) -> tuple[np.ndarray, np.ndarray]:
    """(T_W_Oi, T_W_Of), each (Q, 7), from a CSV file with columns T_W_Oi and T_W_Of of 7 space-separated numbers
    (as `wgp compare` writes trials.csv) or a JSON list of {"T_W_Oi": [7 numbers], "T_W_Of": [7 numbers]}."""
    poses = _read_poses(path, ("T_W_Oi", "T_W_Of"))
    return poses["T_W_Oi"], poses["T_W_Of"]


def read_targets(path) -> np.ndarray:
    """(T, 7) targets for `Ranker.choose`: the T_W_Of column of a file laid out as for `read_queries`."""
    return _read_poses(path, ("T_W_Of",))["T_W_Of"]


def _read_poses(path, keys) -> dict[str, np.ndarray]:
    """{key: (n, 7) poses} of the pose columns `keys` of a CSV or JSON query file (`read_queries`)."""
    import csv
    import json

    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"query file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"query file {path} cannot be read: {e}") from None
    if path.suffix.lower() == ".json":
        try:
            rows = json.loads(text)
        except ValueError as e:
            raise InputError(f"query file {path} is not valid JSON: {e}") from None
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise InputError(f"query file {path} must hold a JSON list of objects with keys {' and '.join(keys)}")
        get = lambda r, k: r.get(k)  # noqa: E731
    elif path.suffix.lower() == ".csv":
        rows = list(csv.DictReader(text.splitlines()))
        get = lambda r, k: None if r.get(k) is None else r[k].split()  # noqa: E731
    else:
        raise InputError(f"query file {path} must end in .csv or .json")
    if not rows:
        raise InputError(f"query file {path} holds no queries")
    out = {}
    for key in keys:
        poses = []
        for i, r in enumerate(rows):
            v = get(r, key)
            try:
                pose = np.asarray(v, dtype=np.float64)
            except (TypeError, ValueError):
                pose = np.empty(0)
            if pose.shape != (7,):
                raise InputError(f"query {i} of {path}: {key} must be 7 numbers [x, y, z, qx, qy, qz, qw], got {v!r}")
            poses.append(pose)
        out[key] = check_poses(f"{key} of {path}", np.stack(poses))
    return out
