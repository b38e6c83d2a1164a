"""`cabletrack users add|list|remove FILE ...`: the users file that the OPC UA server and the operator's
page authenticate against (roles viewer | operator; passwords stored as scrypt hashes)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.markup import escape

from cabletrack.runtime.users import ROLES, Users, UsersError, load_users, write_users

from .common import console, fail, print_json

app = typer.Typer(no_args_is_help=True, help="Users of the running service (OPC UA and the web page): add, list, remove.")


def _existing(path: Path) -> Users:
    return load_users(path) if path.exists() else Users([], str(path))


@app.command()
def add(file: Path = typer.Argument(..., help="The users file (TOML; created if missing)."),
        name: str = typer.Argument(..., help="The user's name."),
        role: str = typer.Option(..., "--role", help=f"One of: {', '.join(ROLES)}."),
        password_stdin: bool = typer.Option(False, "--password-stdin",
                                            help="Read the password from the first line of stdin (scripts).")) -> None:
    """Add a user (or replace its role and password); the password is asked for and stored hashed."""
    try:
        if password_stdin:
            password = sys.stdin.readline().rstrip("\r\n")
        else:
            password = typer.prompt("password", hide_input=True, confirmation_prompt=True)
        users = _existing(file).with_user(name, role, password)
        write_users(users, file)
    except (UsersError, OSError) as err:
        fail(str(err))
    console.print(f"{escape(name)} ({role}) written to {escape(str(file))}; {len(users)} users")


@app.command("list")
def list_(file: Path = typer.Argument(..., help="The users file (TOML)."),
          json: bool = typer.Option(False, "--json", help="Machine-readable output.")) -> None:
    """List the users and their roles (never their hashes)."""
    try:
        users = load_users(file)
    except UsersError as err:
        fail(str(err))
    rows = [{"name": u.name, "role": u.role} for u in users]
    if json:
        print_json(rows)
    else:
        for r in rows:
            console.print(f"{escape(r['name'])}\t{r['role']}")


@app.command()
def remove(file: Path = typer.Argument(..., help="The users file (TOML)."),
           name: str = typer.Argument(..., help="The user to remove.")) -> None:
    """Remove a user."""
    try:
        users = load_users(file)
        if users.get(name) is None:
            raise UsersError(f"{file}: no user {name!r}; users: {', '.join(u.name for u in users) or 'none'}")
        write_users(Users([u for u in users if u.name != name], str(file)), file)
    except UsersError as err:
        fail(str(err))
    console.print(f"{escape(name)} removed from {escape(str(file))}")
