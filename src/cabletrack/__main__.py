"""``python -m cabletrack``: the same command line as ``cabletrack``."""

from cabletrack.cli.main import app

if __name__ == "__main__":
    app(prog_name="cabletrack")
