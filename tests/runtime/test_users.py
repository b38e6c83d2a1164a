"""The users file: scrypt hashes verified (RFC 7914 test vector for the primitive), a password in clear
refused, the one command rule (viewer nothing, operator everything, EStop for any user), and the CLI."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import pytest

from cabletrack.runtime.states import Command
from cabletrack.runtime.users import (Users, UsersError, hash_password, load_users, may_command, verify_password,
                                      write_users)


def test_scrypt_is_rfc7914():
    # RFC 7914 section 12, the second vector: P="password", S="NaCl", N=1024, r=8, p=16, dkLen=64
    got = hashlib.scrypt(b"password", salt=b"NaCl", n=1024, r=8, p=16, dklen=64).hex()
    assert got.startswith("fdbabe1c9d3472007856e7190d01e9fe7c6ad7cbc8237830e77376634b373162")


def test_hash_round_trip_and_salt():
    h1, h2 = hash_password("correct horse"), hash_password("correct horse")
    assert h1 != h2  # salted
    assert verify_password("correct horse", h1) and not verify_password("correct hors", h1)
    with pytest.raises(UsersError, match="at least 8"):
        hash_password("short")


def test_rule():
    assert not any(may_command("viewer", c) for c in Command if c is not Command.ESTOP)
    assert may_command("viewer", "estop") and all(may_command("operator", c) for c in Command)
    assert not may_command(None, Command.ESTOP)


def test_file_round_trip_and_refusals(tmp_path):
    p = tmp_path / "users.toml"
    users = Users([], str(p)).with_user("alice", "operator", "op-secret-1").with_user("vic", "viewer", "view-secret")
    write_users(users, p)
    back = load_users(p)
    assert back.authenticate("alice", "op-secret-1").role == "operator"
    assert back.authenticate("alice", "wrong-pass") is None and back.authenticate("nobody", "op-secret-1") is None
    assert back.authenticate(None, None) is None
    assert (p.stat().st_mode & 0o077) == 0
    p.write_text('[[user]]\nname = "eve"\nrole = "operator"\npassword = "plain"\n')
    with pytest.raises(UsersError, match="in clear is refused"):
        load_users(p)
    p.write_text('[[user]]\nname = "eve"\nrole = "admin"\npassword_hash = "x"\n')
    with pytest.raises(UsersError, match="role = 'admin'; expected one of viewer, operator"):
        load_users(p)
    with pytest.raises(UsersError, match="does not exist"):
        load_users(tmp_path / "none.toml")


def test_cli_add_list_remove(tmp_path):
    p = tmp_path / "u.toml"
    run = lambda *a, inp=None: subprocess.run([sys.executable, "-m", "cabletrack", "users", *a], input=inp,  # noqa: E731
                                              capture_output=True, text=True, timeout=60)
    r = run("add", str(p), "bob", "--role", "viewer", "--password-stdin", inp="bob-password\n")
    assert r.returncode == 0, r.stderr
    assert "bob-password" not in p.read_text()
    r = run("add", str(p), "eve", "--role", "boss", "--password-stdin", inp="eve-password\n")
    assert r.returncode != 0 and "expected one of viewer, operator" in " ".join((r.stderr + r.stdout).split())
    assert json.loads(run("list", str(p), "--json").stdout) == [{"name": "bob", "role": "viewer"}]
    assert run("remove", str(p), "bob").returncode == 0 and len(load_users(p)) == 0
