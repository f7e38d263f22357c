"""The one text reader of the parsers (pipeline/core/text.py) and Joint.replace (pipeline/io/motion.py)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.errors import InputError, MissingInputError
from pipeline.core.text import read_text, read_toml
from pipeline.io.motion import Joint


def test_read_text_turns_old_mac_line_ends_into_newlines_and_keeps_crlf(tmp_path):
    mac, crlf = tmp_path / "mac.txt", tmp_path / "crlf.txt"
    mac.write_bytes(b"a\rb\rc")
    crlf.write_bytes(b"a\r\nb\r\n")
    assert read_text(mac) == "a\nb\nc"
    assert read_text(crlf) == "a\r\nb\r\n"  # the parsers accept CRLF themselves


def test_read_text_replaces_undecodable_bytes(tmp_path):
    p = tmp_path / "latin1.txt"
    p.write_bytes("caf\xe9\n".encode("latin-1"))
    assert read_text(p) == "caf\ufffd\n"


def test_read_text_names_a_missing_file_and_a_folder(tmp_path):
    with pytest.raises(MissingInputError, match="no such file"):
        read_text(tmp_path / "nope.bvh")
    with pytest.raises(InputError, match="is a folder"):
        read_text(tmp_path)


def test_read_toml_says_what_is_missing_and_names_a_bad_file(tmp_path):
    with pytest.raises(MissingInputError, match="skeleton definition not found"):
        read_toml(tmp_path / "none.toml", "skeleton definition not found")
    bad = tmp_path / "bad.toml"
    bad.write_text("a = [1,\n", encoding="utf-8")
    with pytest.raises(InputError, match="not valid TOML") as err:
        read_toml(bad, "missing")
    assert "bad.toml" in str(err.value)
    good = tmp_path / "good.toml"
    good.write_text("[meta]\nname = 'x'\n", encoding="utf-8")
    assert read_toml(good, "missing") == {"meta": {"name": "x"}}


def test_joint_replace_keeps_the_other_fields_and_validates_again():
    j = Joint(
        "a", -1, [1, 2, 3], ("Zrotation", "Xrotation"), end_site=[0, 1, 0], extrinsic=True,
        axis=[10, 0, 0], axis_order="ZYX", axis_mode="offset", translation="add",
        limits=((-1.0, 1.0), (-2.0, 2.0)),
    )  # fmt: skip
    k = j.replace(parent=3)
    assert k.parent == 3 and k.name == j.name and k.channels == j.channels and k.limits == j.limits
    assert (k.extrinsic, k.axis_order, k.axis_mode, k.translation) == (True, "ZYX", "offset", "add")
    np.testing.assert_array_equal(k.offset, j.offset)
    np.testing.assert_array_equal(k.end_site, j.end_site)
    assert k.has_axis and j.parent == -1  # the original is unchanged
    with pytest.raises(InputError, match="unknown channel"):
        j.replace(channels=("Qrotation", "Xrotation"))
