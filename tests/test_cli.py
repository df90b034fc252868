"""The command table, start-up cost, and third-party format plugins through the `dlord.formats` entry points."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from click.testing import CliRunner

from dlord.cli.main import COMMANDS, cli
from tests.conftest import ROOT

CARD = ("preprocess", "train", "encode", "stylize", "sample", "evaluate")


def test_help_lists_every_command_of_the_card():
    result = CliRunner().invoke(cli, ["--help"])
    assert result.exit_code == 0
    for name in (*CARD, "convert", "info"):
        assert name in COMMANDS and f"  {name}" in result.output


def test_help_and_format_commands_do_not_import_torch(tmp_path):
    code = textwrap.dedent(f"""
        import sys
        from dlord.cli.main import cli
        for args in (["--help"], ["stylize", "--help"], ["train", "--help"],
                     ["info", {str(ROOT / 'examples' / 'data' / 'proud_walk.bvh')!r}]):
            try:
                cli(args, standalone_mode=False)
            except SystemExit:
                pass
        print("torch" in sys.modules, "matplotlib" in sys.modules)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "False False"


def test_an_option_of_one_value_given_twice_is_refused(tmp_path):
    """click kept the last of two --content / -o without a word: the first clip was never restyled."""
    clip = ROOT / "tests" / "fixtures" / "bvh" / "neutral_13_000.bvh"
    runner = CliRunner()
    result = runner.invoke(cli, ["convert", str(clip), "-o", str(tmp_path / "a.csv"), "-o", str(tmp_path / "b.csv")])
    assert result.exit_code == 2 and "-o / --output given 2 times: it takes one value" in result.output
    assert not list(tmp_path.iterdir())
    result = runner.invoke(cli, ["stylize", "--style", "angry", "--content", str(clip), "--content", str(clip)])
    assert result.exit_code == 2 and "--content given 2 times" in result.output
    result = runner.invoke(cli, ["convert", str(clip), "-q", "-q", "-o", str(tmp_path / "a.csv")])  # flags may repeat
    assert result.exit_code == 0, result.output


def test_the_output_rate_bounds_are_defined_once():
    """stylize --fps takes the rates the stylizer accepts for a computed output rate: one pair of bounds, in
    formats/ (the command line reads it without importing the models)."""
    from dlord.cli.stylize import command
    from dlord.formats.motion import MAX_FPS, MIN_FPS

    fps = next(p for p in command.params if p.name == "fps")
    assert (fps.type.min, fps.type.max) == (MIN_FPS, MAX_FPS) == (0.001, 10000)
    code = "import sys; from dlord.models import stylizer; from dlord.formats import motion; " \
           "assert (stylizer.MIN_FPS, stylizer.MAX_FPS) == (motion.MIN_FPS, motion.MAX_FPS); " \
           "print('ok')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
    proc = subprocess.run([sys.executable, "-c", "import sys; import dlord.cli.stylize; "
                           "print('torch' in sys.modules, 'dlord.models.stylizer' in sys.modules)"],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == "False False", proc.stderr


def test_a_plugin_package_adds_a_format(tmp_path):
    """A package that declares a FormatSpec under [project.entry-points."dlord.formats"] is picked up."""
    (tmp_path / "xyz_plugin").mkdir()
    (tmp_path / "xyz_plugin" / "__init__.py").write_text(textwrap.dedent("""
        import numpy as np
        from dlord.formats import FormatSpec, Motion

        def read_xyz(path, **opts):
            data = np.loadtxt(path).reshape(-1, 1, 3)
            return Motion(data, ["point"], [], fps=60.0, units="m", up_axis="z", source=str(path))

        FORMAT = FormatSpec("xyz", ("xyz",), reader=read_xyz, description="one point per line")
    """))
    dist = tmp_path / "xyz_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: xyz-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[dlord.formats]\nxyz = xyz_plugin:FORMAT\n")
    take = tmp_path / "take.xyz"
    take.write_text("0 0 0\n1 0 0\n2 0 1\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    run = [sys.executable, "-m", "dlord.cli.main"]
    info = subprocess.run([*run, "info", str(take)], capture_output=True, text=True, env=env, timeout=60)
    assert info.returncode == 0, info.stderr
    assert "3 frames" in info.stdout and "60 fps" in info.stdout
    out = tmp_path / "take.csv"
    conv = subprocess.run([*run, "convert", str(take), "-o", str(out)], capture_output=True, text=True, env=env,
                          timeout=60)
    assert conv.returncode == 0, conv.stderr
    from dlord import formats

    assert formats.read(out).positions[2, 0].tolist() == [2.0, 0.0, 1.0]
    # without the plugin on the path the same file is refused with the known extensions named
    bare = subprocess.run([*run, "info", str(take)], capture_output=True, text=True, timeout=60, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert bare.returncode == 1 and ".xyz" in bare.stderr and "bvh" in bare.stderr
