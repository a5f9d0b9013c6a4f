"""`hexo-keygen [PATH]`: creates a private key file, prints its path and never the key, refuses to
overwrite (no --force), exits 2 with the message on error; the console scripts are declared."""
from __future__ import annotations

import os
import pathlib
import re
import shutil
import stat
import subprocess
import sys

import pytest

from hexo_common import keygen
from hexo_common.signing import load_key

SETUP_PY = pathlib.Path(__file__).resolve().parents[2] / "src" / "hexo_common" / "setup.py"


def test_creates_a_private_key_and_prints_only_the_path(tmp_path, capsys):
    path = tmp_path / "deploy" / "command.key"
    assert keygen.main([str(path)]) == 0
    out, err = capsys.readouterr()
    assert str(path) in out and err == ""
    text = path.read_text()
    assert re.fullmatch(r"[0-9a-f]{64}\n", text)
    assert text.strip() not in out and text.strip()[:16] not in out      # the key is never printed
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(path.parent).st_mode) == 0o700
    assert load_key(str(path)) == bytes.fromhex(text.strip())


def test_refuses_to_overwrite_and_has_no_force(tmp_path, capsys):
    path = tmp_path / "command.key"
    assert keygen.main([str(path)]) == 0
    before = path.read_text()
    capsys.readouterr()
    assert keygen.main([str(path)]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "refusing to overwrite" in err and str(path) in err
    assert path.read_text() == before
    with pytest.raises(SystemExit) as info:
        keygen.main(["--force", str(path)])
    assert info.value.code == 2
    assert path.read_text() == before


def test_default_path_from_the_environment(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HEXO_KEY_FILE", str(tmp_path / "env.key"))
    assert keygen.main([]) == 0
    assert (tmp_path / "env.key").is_file() and str(tmp_path / "env.key") in capsys.readouterr().out
    monkeypatch.delenv("HEXO_KEY_FILE")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert keygen.main([]) == 0
    assert (tmp_path / "home" / ".config" / "hexo" / "command.key").is_file()


def test_unwritable_location_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert keygen.main([str(blocker / "command.key")]) == 2
    assert "hexo-keygen: error:" in capsys.readouterr().err


def test_console_scripts_are_declared_and_run(tmp_path):
    text = SETUP_PY.read_text()
    assert '"hexo-keygen = hexo_common.keygen:main"' in text
    assert '"hexo-operator = hexo_common.operator_cli:main"' in text
    exe = shutil.which("hexo-keygen")
    cmd = [exe] if exe else [sys.executable, "-m", "hexo_common.keygen"]
    path = tmp_path / "k"
    proc = subprocess.run([*cmd, str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert path.read_text().strip() not in proc.stdout
    again = subprocess.run([*cmd, str(path)], capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "refusing to overwrite" in again.stderr
