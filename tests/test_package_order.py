"""The package order of DESIGN.md: a package imports only packages below it, never one above.

    geometry < exchange < plant < sun < optics < cdpr < camera < calibration < vision < pose
             < control < sim < runtime < report < web < cli

(exchange, the files users exchange, sits at the bottom beside geometry: it imports geometry only.)
Every import counts, at the top of a module and inside a function alike: a function-level import
is still a dependency, only a later one. The same order is stated in docs/conventions.md.
"""

from __future__ import annotations

import ast
from pathlib import Path

import cabletrack

ORDER = ("geometry", "exchange", "plant", "sun", "optics", "cdpr", "camera", "calibration", "vision",
         "pose", "control", "sim", "runtime", "report", "web", "cli")
RANK = {p: i for i, p in enumerate(ORDER)}


def _imported_modules(node: ast.AST, module: str, is_package: bool) -> list[str]:
    """The absolute module names an import statement names (``from a import b`` gives a.b and a)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if node.level:  # relative: resolve against the importing module's package
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        mod = ".".join(base + ([node.module] if node.module else []))
    else:
        mod = node.module or ""
    return [mod] + [f"{mod}.{a.name}" for a in node.names]


def violations(src_root) -> list[tuple[str, int, str, str]]:
    """(module, line, its package, the imported package above it) for every import against the order
    in the tree ``src_root`` (the folder that holds ``cabletrack``)."""
    src_root = Path(src_root)
    out = []
    for path in sorted((src_root / "cabletrack").rglob("*.py")):
        rel = path.relative_to(src_root).with_suffix("")
        is_package = rel.name == "__init__"
        parts = rel.parts[:-1] if is_package else rel.parts
        module = ".".join(parts)
        if len(parts) < 2 or parts[1] not in RANK:
            continue
        own = parts[1]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            seen = set()
            for name in _imported_modules(node, module, is_package):
                p = name.split(".")
                if len(p) < 2 or p[0] != "cabletrack" or p[1] not in RANK:
                    continue
                if RANK[p[1]] > RANK[own] and p[1] not in seen:
                    seen.add(p[1])
                    out.append((module, node.lineno, own, p[1]))
    return out


def test_every_package_is_in_the_order():
    """A new package must be placed in the order (and in DESIGN.md) before it is used."""
    root = Path(cabletrack.__file__).parent
    packages = {p.name for p in root.iterdir() if (p / "__init__.py").is_file()}
    assert packages <= set(ORDER), f"packages missing from the order: {sorted(packages - set(ORDER))}"


def test_no_package_imports_one_above_it():
    found = violations(Path(cabletrack.__file__).parents[1])
    assert not found, "imports against the package order:\n" + "\n".join(
        f"  {m}:{line} ({own}) imports {above}" for m, line, own, above in found)


def test_the_check_sees_function_level_and_relative_imports(tmp_path):
    """The checker itself: an import inside a function and a relative import are both caught."""
    pkg = tmp_path / "cabletrack"
    (pkg / "pose").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "pose" / "__init__.py").write_text("from ..geometry import transforms\n")
    (pkg / "pose" / "a.py").write_text("def f():\n    from cabletrack.sim import render\n")
    (pkg / "pose" / "b.py").write_text("from ..report import plots\nfrom . import a\nfrom cabletrack import cli\n")
    found = violations(tmp_path)
    assert sorted((m, above) for m, _, _, above in found) == [
        ("cabletrack.pose.a", "sim"), ("cabletrack.pose.b", "cli"), ("cabletrack.pose.b", "report")]
