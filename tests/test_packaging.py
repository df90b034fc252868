"""The installed distribution is one namespace, `dlord`: no top-level `formats` / `models` to shadow or be shadowed."""
from __future__ import annotations

import subprocess
import sys

from tests.conftest import ROOT


def test_install_puts_only_the_dlord_namespace_in_site_packages(tmp_path):
    target = tmp_path / "site"
    build = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                            "--target", str(target), str(ROOT)], capture_output=True, text=True, timeout=300,
                           cwd=tmp_path)
    assert build.returncode == 0, build.stderr
    packages = sorted(p.name for p in target.iterdir() if not p.name.endswith(".dist-info") and p.name != "bin")
    assert packages == ["dlord"]
    # a user's own `models/` and `formats/` folders in the working directory must not shadow ours
    work = tmp_path / "work"
    for shadow in ("models", "formats"):
        (work / shadow).mkdir(parents=True)
        (work / shadow / "__init__.py").write_text("raise ImportError('the user folder was imported')\n")
    code = ("import sys, importlib.util as u; sys.path.insert(0, sys.argv[1]); "
            "from dlord.formats import FormatSpec, Motion; import dlord.models.engine as e; import dlord.cli.main; "
            "import dlord.formats as f; "
            "print(f.__file__.startswith(sys.argv[1]), u.find_spec('dlord_cli') is None, e.DEFAULT_MODEL.is_file(), "
            "sorted(m for m in sys.modules if m.split('.')[0] in ('formats', 'models', 'dlord_cli')))")
    check = subprocess.run([sys.executable, "-c", code, str(target)], capture_output=True, text=True,
                           timeout=120, cwd=work)
    assert check.returncode == 0, check.stderr
    assert check.stdout.split() == ["True", "True", "True", "[]"]
    installed = subprocess.run([sys.executable, "-I", "-c", "import sys, importlib.util as u; "
                                "sys.path[:0] = [sys.argv[1]]; print(u.find_spec('models'), u.find_spec('formats'))",
                                str(target)], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert installed.stdout.split() == ["None", "None"]


def _imported(path) -> set[str]:
    """Every module a source file imports, at its top or inside a function, by its `dlord.` name (relative imports
    of models/ resolved)."""
    import ast

    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = "dlord.models." if node.level else ""
            names.add(base + (node.module or ""))
    return names


def test_nothing_imports_upward():
    """ARCHITECTURE.md: formats imports neither models nor cli, models never cli, and the modules the stylizer
    is built on never import it (output.toe_floors took `floor_height` from the stylizer; it is the floor of
    formats.body.contacts)."""
    upward = {"formats": ("dlord.models", "dlord.cli"), "models": ("dlord.cli",)}
    for room, refused in upward.items():
        for path in (ROOT / room).rglob("*.py"):
            assert not [m for m in _imported(path) if m.startswith(refused)], path
    below = [m.removeprefix("dlord.models.") for m in _imported(ROOT / "models" / "stylizer.py")
             if m.startswith("dlord.models.")]
    assert below
    for module in below:
        assert "dlord.models.stylizer" not in _imported(ROOT / "models" / f"{module}.py"), module
