"""The `cabletrack` command line. Each command group lives in its own module; this file wires them.

The CLI formats and prints; the logic it calls lives in the library packages (DESIGN.md).
Help is plain text (``rich_markup_mode=None``): rich markup would eat the units in brackets, ``[m]``, ``[px]``.
"""

from __future__ import annotations

import importlib
import logging
import sys

import typer

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None,
                  help="cabletrack: tracking system of a cable-suspended solar receiver (sun, optics, cable "
                       "robot, cameras, pose, control, digital twin). Units are SI; degrees only in *_deg "
                       "options.")


def _version(value: bool) -> None:
    if value:
        from cabletrack import __version__

        typer.echo(f"cabletrack {__version__}")
        raise typer.Exit()


@app.callback()
def _main(verbose: bool = typer.Option(False, "--verbose", "-v", help="Log progress to stderr."),
          version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s",
                        handlers=[_StderrHandler()])


class _StderrHandler(logging.StreamHandler):
    """A handler on whatever sys.stderr is now: the app run twice in one process (tests, notebooks) does not
    log into the first run's closed stream."""

    def __init__(self):
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):  # logging.StreamHandler assigns it; the property always follows sys.stderr
        pass


# (module, attribute, group name or None for top-level commands registered by the module itself)
_GROUPS = [
    ("cabletrack.cli.plant", "app", "plant"),
    ("cabletrack.cli.sun", "register", None),
    ("cabletrack.cli.aim", "register", None),
    ("cabletrack.cli.cdpr", "app", "cdpr"),
    ("cabletrack.cli.calib", "app", "calib"),
    ("cabletrack.cli.render", "app", "render"),
    ("cabletrack.cli.detect", "register", None),
    ("cabletrack.cli.pose", "app", "pose"),
    ("cabletrack.cli.simulate", "register", None),
    ("cabletrack.cli.demo", "register", None),
    ("cabletrack.cli.telemetry", "app", "telemetry"),
    ("cabletrack.cli.run", "register", None),
    ("cabletrack.cli.lab", "app", "lab"),
    ("cabletrack.cli.users", "app", "users"),
    ("cabletrack.cli.opcua", "app", "opcua"),
    ("cabletrack.cli.view", "register", None),
    ("cabletrack.cli.twin", "app", "twin"),
]

for _module, _attr, _name in _GROUPS:
    try:
        _mod = importlib.import_module(_module)
    except ModuleNotFoundError as _err:
        if _err.name != _module:  # a missing dependency inside a module is a real error
            raise
        continue  # that command group is not built yet
    if _name is None:
        getattr(_mod, _attr)(app)
    else:
        app.add_typer(getattr(_mod, _attr), name=_name)


def _unescape_help(typer_app: typer.Typer) -> None:
    """Help is plain text: a rich escape written for the old markup mode (``\\[m]``) would show its backslash."""
    import inspect

    callbacks = [c.callback for c in typer_app.registered_commands]
    if typer_app.registered_callback is not None:
        callbacks.append(typer_app.registered_callback.callback)
    for cb in filter(None, callbacks):
        for prm in inspect.signature(cb).parameters.values():
            info = prm.default
            if isinstance(getattr(info, "help", None), str) and "\\[" in info.help:
                info.help = info.help.replace("\\[", "[")
    for group in typer_app.registered_groups:
        _unescape_help(group.typer_instance)


_unescape_help(app)


if __name__ == "__main__":
    app()
