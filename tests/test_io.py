import json

import numpy as np
import pytest

from intentnav.io import atomic_path, write_json, write_text


def test_atomic_path_renames_on_success_and_keeps_the_old_file_on_failure(tmp_path):
    target = tmp_path / "sub" / "a.npy"
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp.suffix == ".npy" and tmp != target
        np.save(tmp, np.arange(3))
    np.testing.assert_array_equal(np.load(target), np.arange(3))
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        np.save(tmp, np.arange(5))
        raise RuntimeError("interrupted mid-write")
    np.testing.assert_array_equal(np.load(target), np.arange(3))  # the old file is intact
    assert sorted(p.name for p in target.parent.iterdir()) == [".intentnav", "a.npy"]  # no temporary left


def test_write_json_and_text(tmp_path):
    write_json({"a": [1, 2]}, tmp_path / "x.json")
    assert json.loads((tmp_path / "x.json").read_text()) == {"a": [1, 2]}
    write_text("hello\n", tmp_path / "x.md")
    assert (tmp_path / "x.md").read_text() == "hello\n"


def test_an_unwritable_output_file_is_refused_before_any_work(tmp_path):
    from intentnav.errors import OutputError
    from intentnav.io import require_writable

    require_writable(tmp_path / "new" / "deeper" / "r.json")  # folders to be made: fine
    assert not (tmp_path / "new").exists()  # and nothing is made yet
    (tmp_path / "f").write_text("x")
    for bad, says in ((tmp_path / "f" / "r.json", "is a file"), (tmp_path, "is a folder")):
        with pytest.raises(OutputError, match=says):
            require_writable(bad)
