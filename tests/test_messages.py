"""One message grammar and one error-type rule for both validation layers (issue 22 item 4).

wgp's config fields (`wgp.fields`, `ConfigError`) and warp_kernels' inputs (`warp_kernels._validate`,
`InputError`) both say ``"NAME must ALLOWED, got VALUE"`` on one line. `ConfigError` is for a
setting (a config / TOML field), `InputError` for data or an argument (`wgp/errors.py`).
"""

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest

import warp_kernels
from warp_kernels import resolve_device
from warp_kernels._validate import check_array, check_int_array, check_poses, check_scalar, check_vec3
from warp_kernels.fk import eval_fk
from warp_kernels.ik import IKConfig
from wgp import fields
from wgp.config import load_run_config
from wgp.errors import ConfigError, InputError
from wgp.episodes import EpisodeConfig
from wgp.robot import load_robot
from wgp.scene import SceneConfig
from wgp.transforms import check_poses as wgp_check_poses

GRAMMAR = re.compile(r"^\S+ must .*, got .+$")
REPO = Path(__file__).resolve().parent.parent

_CONFIG_ERRORS = {  # id -> a call that must raise a ConfigError
    "number": lambda: fields.number("step", 0.0, 0.001, 0.5, "m"),
    "number-not-a-number": lambda: fields.number("step", "x", 0.001, 0.5, "m"),
    "integer": lambda: fields.integer("count", 1.5, 1, 10),
    "numbers": lambda: fields.numbers("size", (1.0,), 0.0, 1.0, size=2),
    "integers-repeat": lambda: fields.integers("pedestals", (1, 1), 0, 9),
    "member": lambda: EpisodeConfig(spin_mode="spiral"),
    "scene-span": lambda: SceneConfig(pedestal_size=(1.5, 0.2)),
    "support-faces": lambda: EpisodeConfig(support_faces=()),
    "toml-section-key": lambda: load_run_config(overrides={"pairing": {"foo": 1}}),
}

_KERNEL_ERRORS = {  # id -> a call that must raise warp_kernels.InputError
    "shape": lambda: check_array("q", np.zeros((3, 2)), (None, 7), "cpu"),
    "finite": lambda: check_array("q", [[0.0, np.nan]], (None, 2), "cpu"),
    "at-least": lambda: check_array("tol", [0.1, -1.0], (None,), "cpu", lo=0.0),
    "dtype": lambda: check_array("q", [["a", "b"]], (None, 2), "cpu"),
    "int-values": lambda: check_int_array("mode", [0, 5], (2,), "cpu", allowed={0: "none", 1: "held"}),
    "unit-quaternion": lambda: check_poses("T_W_O", [[0, 0, 0, 0, 0, 0, 1.021]], None, "cpu"),
    "scalar": lambda: check_scalar("cutoff", 0.0, lo=0.0, lo_open=True, unit="m"),
    "vec3": lambda: check_vec3("offset", [1.0, 2.0]),
    "device": lambda: resolve_device("cuda:99"),
    "ik-config": lambda: IKConfig(max_iters=0),
    "ik-config-mode": lambda: IKConfig(seed_mode="sobol"),
}


@pytest.mark.parametrize("name", list(_CONFIG_ERRORS))
def test_a_config_field_error_is_a_one_line_config_error_in_the_grammar(name):
    with pytest.raises(ConfigError) as err:
        _CONFIG_ERRORS[name]()
    assert not isinstance(err.value, warp_kernels.InputError), "a setting is a ConfigError, not an InputError"
    assert GRAMMAR.match(str(err.value)), str(err.value)


@pytest.mark.parametrize("name", list(_KERNEL_ERRORS))
def test_a_kernel_input_error_is_a_one_line_input_error_in_the_grammar(name):
    with pytest.raises(warp_kernels.InputError) as err:
        _KERNEL_ERRORS[name]()
    assert not isinstance(err.value, ConfigError)
    assert GRAMMAR.match(str(err.value)), str(err.value)


def test_examples_of_the_grammar_read_as_documented():
    messages = {}
    for key, call in (("shape", _KERNEL_ERRORS["shape"]), ("quat", _KERNEL_ERRORS["unit-quaternion"]),
                      ("field", _CONFIG_ERRORS["number"])):
        with pytest.raises(ValueError) as err:
            call()
        messages[key] = str(err.value)
    assert messages["shape"] == "q must have shape (batch, 7), got (3, 2)"
    assert messages["quat"] == "T_W_O must have unit quaternions [qx, qy, qz, qw] (norm within ±0.001), got norm 1.021000 at [0]"
    assert messages["field"] == "step must be in [0.001, 0.5] m, got 0.0"
    with pytest.raises(warp_kernels.InputError, match=r"^device must be one of cpu.*, got 'cuda:99' \((not available|no CUDA driver)\)$"):
        resolve_device("cuda:99")


def test_wgp_input_errors_are_kernel_input_errors_and_share_the_grammar():
    """wgp's own data checks raise wgp's InputError, a subclass of the kernel one, in the same grammar."""
    for bad in ([[0, 0, 0, 0, 0, 0, 2.0]], [[0, np.nan, 0, 0, 0, 0, 1.0]]):
        with pytest.raises(InputError) as err:
            wgp_check_poses("T_W_O", bad)
        assert isinstance(err.value, warp_kernels.InputError) and GRAMMAR.match(str(err.value)), str(err.value)
    with pytest.raises(warp_kernels.InputError, match=r"^q must have shape \(batch, 7\), got \(3, 2\)$"):  # a launcher's check
        eval_fk(load_robot().chain(), np.zeros((3, 2)))


def _message_text(node) -> str | None:
    """The literal text of an error message (f-string parts outside {} kept, each {} as "{}"), or None."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        return "".join(v.value if isinstance(v, ast.Constant) else "{}" for v in node.values)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        left, right = _message_text(node.left), _message_text(node.right)
        return None if left is None else left + (right or "{}")
    return None


def test_every_warp_kernels_message_is_written_in_the_grammar():
    """Every `InputError(...)` / `_fail(...)` in warp_kernels reads "... must ..., got ..." (a scan of the source)."""
    found = []
    for path in sorted((REPO / "warp_kernels").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "InputError" and node.args:
                text = _message_text(node.args[0])
                found.append((path.name, node.lineno, text))
                assert text is not None and re.search(r" must .*, got ", text), f"{path.name}:{node.lineno}: {text!r}"
    assert len(found) > 40, "the scan must see the launchers' messages"


def test_label_config_checks_every_field_that_builds_an_ik_config():
    """IKConfig stays a kernel-level InputError: wgp's LabelConfig accepts only values IKConfig accepts (ConfigError before)."""
    from wgp import context
    from wgp.context import LabelConfig

    lows = dict(ik_pos_tol=1e-12, ik_rot_tol=1e-12, ik_max_iters=1, ik_track_iters=1, ik_seeds=1, ik_rng_seed=0,
                max_joint_jump=1e-12)
    highs = dict(ik_pos_tol=0.01, ik_rot_tol=0.1, ik_max_iters=1000, ik_track_iters=1000, ik_seeds=1024,
                 ik_rng_seed=2**31 - 1, max_joint_jump=math.pi)
    for values in (lows, highs):
        configs = context.ik_configs(LabelConfig(**values))
        assert set(configs) == {"fresh", "track", "chain"} and all(isinstance(c, IKConfig) for c in configs.values())
    for name, bad in (("ik_pos_tol", 0.0), ("ik_max_iters", 0), ("ik_rng_seed", 2**31), ("max_joint_jump", 4.0)):
        with pytest.raises(ConfigError, match=rf"^labels\.{name} must "):
            LabelConfig(**{name: bad})
