"""The dual-output feasibility MLP (paper, "Model Architecture"; torch is imported here and in `wgp.train` only).

z = concat(pose block, [φ_C = LayerNorm(MLP(corners))], [φ_m = MLP(meta)]) → trunk 128–128–64 (ReLU,
dropout; `TRUNK`, or the widths a run names) → two logits (s_IK, s_COL). Higher = more feasible (DESIGN.md
"Label polarity"). Variant ik_wrist (ours): s_IK comes instead from its own MLP (`IK_TOWER`, ReLU, no dropout) on
the ``ik_wrist`` block alone, and the trunk gives s_COL only.
"""

import torch
from torch import nn

__all__ = ["TRUNK", "IK_TOWER", "Dropout", "FeasibilityMLP"]

TRUNK = (128, 128, 64)
"""The default trunk widths (`TrainConfig.trunk`)."""

IK_TOWER = (256, 256, 256)
"""Widths of the IK tower of variant ik_wrist (`bench/ik_from_wrist.py`'s network)."""


class Dropout(nn.Dropout):
    """`nn.Dropout` whose mask comes from `torch.rand` (vectorised on the CPU) instead of `bernoulli_` (drawn one
    element at a time there): the same distribution; the mask of a 4096 × 128 layer costs 2.5 ms instead of 4.1, a
    whole training step is within the machine's noise of `nn.Dropout` (0.90–1.10× in four paired runs, `bench/train.py`)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        return x * ((torch.rand_like(x) >= self.p) * (1.0 / (1.0 - self.p)))


class FeasibilityMLP(nn.Module):
    """Dual-head MLP over the blocks of a `wgp.features.FeatureSpec`.

    Args:
        dims: block widths, `FeatureSpec.dims` ({"pose", "corners", "meta", "ik_wrist"}; 0 = block absent).
        hidden: trunk widths.
        dropout: dropout after each trunk layer, in [0, 1).
        corner_width, meta_width: output widths of the corner and meta sub-MLPs.
    """

    def __init__(self, dims: dict, *, hidden=TRUNK, dropout: float = 0.1, corner_width: int = 32, meta_width: int = 16):
        super().__init__()
        self.corners = (nn.Sequential(nn.Linear(dims["corners"], 64), nn.ReLU(), nn.Linear(64, corner_width),
                                      nn.LayerNorm(corner_width)) if dims["corners"] else None)
        self.meta = nn.Sequential(nn.Linear(dims["meta"], meta_width), nn.ReLU()) if dims["meta"] else None
        width = dims["pose"] + (corner_width if self.corners is not None else 0) + (meta_width if self.meta is not None else 0)
        layers = []
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU(), Dropout(dropout)]
            width = h
        self.trunk = nn.Sequential(*layers)
        self.ik_tower = None
        if dims.get("ik_wrist", 0):
            tower, w = [], dims["ik_wrist"]
            for h in IK_TOWER:
                tower += [nn.Linear(w, h), nn.ReLU()]
                w = h
            self.ik_tower = nn.Sequential(*tower, nn.Linear(w, 1))
        self.heads = nn.Linear(width, 2 if self.ik_tower is None else 1)  # columns IK, COL; COL alone beside a tower

    def forward(self, pose: torch.Tensor, corners: torch.Tensor | None = None, meta: torch.Tensor | None = None,
                ik_wrist: torch.Tensor | None = None) -> torch.Tensor:
        """(n, 2) logits (IK, COL) from the blocks (n, dims[...])."""
        z = [pose]
        if self.corners is not None:
            z.append(self.corners(corners))
        if self.meta is not None:
            z.append(self.meta(meta))
        out = self.heads(self.trunk(torch.cat(z, dim=1)))
        return out if self.ik_tower is None else torch.cat([self.ik_tower(ik_wrist), out], dim=1)
