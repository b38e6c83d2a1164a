"""Importing the report and CLI modules, and saving their figures, leaves the user's matplotlib backend alone."""

import os
import subprocess
import sys
import textwrap

CODE = textwrap.dedent("""
    import importlib, pkgutil
    import matplotlib
    matplotlib.use("svg")  # a user's own choice, as a notebook makes one; not the Agg the modules once forced
    import cabletrack.cli, cabletrack.report
    names = [m.name for pkg in (cabletrack.report, cabletrack.cli)
             for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")]
    for n in names:
        importlib.import_module(n)
    after_import = matplotlib.get_backend()
    from matplotlib.figure import Figure
    from cabletrack.report.plots import png_base64
    fig = Figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    assert png_base64(fig)[:4] == "iVBO"  # a PNG, made without pyplot or Agg as the backend
    print(len(names), after_import, matplotlib.get_backend())
""")


def test_imports_and_saving_keep_the_backend():
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    r = subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    n, after_import, after_save = r.stdout.split()
    assert int(n) >= 10
    assert after_import == "svg" and after_save == "svg"
