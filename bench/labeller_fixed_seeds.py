"""An experiment's labeller (issue 20, item 5): `wgp.labels` with every generated IK seed drawn from the one fixed
low-discrepancy sequence (`IKSeedMode.DETERMINISTIC`) instead of the content-keyed random streams, so the branch the
labels are read on is a function of the targets alone.

    PYTHONPATH=bench wgp label --preset paper --labeller labeller_fixed_seeds --out runs/paper_fixed --workers 2
    wgp train --data runs/paper_fixed --out runs/main_gt_fixed --target gt --epochs 40

The manifest records the labeller's name, so such a dataset is never taken for one of `wgp.labels`.
"""

import dataclasses

from warp_kernels import IKSeedMode
from wgp.labels import LABELLER_VERSION, label_definition, label_shard, make_robot_context  # noqa: F401  (the protocol)


def make_label_context(scene, **kwargs):
    """`wgp.labels.make_label_context`, its IK configs switched to the fixed seed sequence."""
    ctx = make_robot_context(scene, **kwargs)
    ctx.ik = {name: dataclasses.replace(cfg, seed_mode=IKSeedMode.DETERMINISTIC) for name, cfg in ctx.ik.items()}
    return ctx
