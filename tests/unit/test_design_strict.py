"""Command line: a typo in a model file is exit 2 with the key, its place and the nearest valid key named."""

import subprocess
import sys

import pytest
import yaml
from hybrid_common.model import load_model


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "hybrid_design.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("where, needle", [
    ("floor", "floors[3].stifness: unknown key; did you mean story_stiffness?"),
    ("top", "devise: unknown key; did you mean devices?"),
    ("device", "devices[1].uper: unknown key; did you mean upper?"),
])
def test_cli_model_typo_exit_2_names_the_key(tmp_path, where, needle):
    d = load_model("lab-5story-si").to_dict()
    if where == "floor":
        d["floors"][2]["stifness"] = d["floors"][2].pop("story_stiffness")
    elif where == "top":
        d["devise"] = d.pop("devices")
    else:
        d["devices"][1]["uper"] = d["devices"][1].pop("upper")
    f = tmp_path / "typo.yaml"
    f.write_text(yaml.safe_dump(d))
    r = _cli("--model", str(f), "--mode", "active", "--quiet")
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr


def test_cli_box_error_plain_number():
    r = _cli("--mode", "active", "--p", "story_1.damping=5", "--quiet")
    assert r.returncode == 2
    assert "p[story_1.damping] = 5.0 is outside its box" in r.stderr and "np.float64" not in r.stderr


def test_binary_model_and_evaluation_model_files_are_invalid_input(tmp_path):
    """A binary file given as a model or an evaluation model is an input error naming it, not a codec crash."""
    from hybrid_common.evaluation_model import load_evaluation_model
    from hybrid_common.model import ModelError

    path = tmp_path / "photo.yaml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    with pytest.raises(ModelError, match=r"^model: .*photo.yaml' is not a text file"):
        load_model(path)
    with pytest.raises(ModelError, match=r"^evaluation model: .*photo.yaml' is not a text file"):
        load_evaluation_model(path)
