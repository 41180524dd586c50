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
