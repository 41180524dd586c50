"""gsmpc/files.py: the user's cache folder (the writers' atomic files are tested through their
users: the logs, the plan cache, the sweep datasets)."""

from gsmpc.files import user_cache_dir


def test_the_users_cache_folder_is_the_variable_then_xdg_then_home(monkeypatch, tmp_path):
    monkeypatch.setenv("GSMPC_TEST_FOLDER", str(tmp_path / "mine"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert user_cache_dir("GSMPC_TEST_FOLDER", "plans") == tmp_path / "mine"
    monkeypatch.setenv("GSMPC_TEST_FOLDER", "")  # empty: not set
    assert user_cache_dir("GSMPC_TEST_FOLDER", "plans") == tmp_path / "xdg" / "gsmpc" / "plans"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert user_cache_dir("GSMPC_TEST_FOLDER", "compiled") == tmp_path / "home" / ".cache" / "gsmpc" / "compiled"


def test_only_a_staging_folder_is_removed(tmp_path):
    from gsmpc.files import remove_stage, stage_dir

    final = tmp_path / "runs" / "pulse_xd1"
    staged = stage_dir(final)
    (staged / "A.csv").write_text("t\n")
    keep = tmp_path / "runs" / "kept.txt"
    keep.write_text("mine")
    for wrong in (tmp_path / "runs", final.parent / "pulse_xd1", tmp_path / "runs" / ".", staged.parent / "x.tmp"):
        try:
            remove_stage(wrong)
        except ValueError as e:
            assert "is not a staging folder of stage_dir" in str(e)
        else:
            raise AssertionError(f"{wrong} was taken for a staging folder")
    assert keep.read_text() == "mine" and (staged / "A.csv").exists()
    remove_stage(staged)
    assert not staged.exists() and keep.exists()
