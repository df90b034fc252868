"""`dlord.formats.draw.viewer` and `dlord view`: the page is loaded in a real headless browser (Debian's chromium),
its own JavaScript reports what it shows after the scrubber is moved, and a screenshot must show the figures."""
from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from dlord import formats
from dlord.cli.main import cli
from dlord.formats.body.normalize import up_rotation
from dlord.formats.body.skeleton import static_root_markers
from dlord.formats.draw import plotstyle
from dlord.formats.draw.viewer import MISSING, quantize, view_document, write_view
from dlord.formats.errors import FormatError

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "tests" / "fixtures" / "bvh" / "dataset-2_raise-up-left-hand_active_003.bvh"  # 30 fps, cm, joint_Root
XIA = ROOT / "tests" / "fixtures" / "bvh" / "neutral_18_000.bvh"  # 120 fps, unknown units
MHAD = ROOT / "tests" / "fixtures" / "markers" / "skl_s01_a01_r01_pos_head150.csv"  # joint positions with bones
MARKERS = ROOT / "tests" / "fixtures" / "markers" / "pc_real.c3d"  # markers, no bones, gaps
BROWSER_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--hide-scrollbars", "--no-first-run", "--disable-extensions",
                 "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--virtual-time-budget=3000"]


def browser() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    pytest.skip("no headless browser: install Debian's chromium (apt-get install chromium; `make test` does it)")


def run_browser(tmp_path: Path, *arguments: str) -> str:
    done = subprocess.run([browser(), *BROWSER_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", *arguments],
                          capture_output=True, text=True, timeout=120)
    return done.stdout


def expected_metres(motion, scale: float) -> np.ndarray:
    """What the file says, independently of the viewer: Z up, in metres."""
    return motion.positions.astype(np.float64) @ up_rotation(motion.up_axis).T * scale


# The probe, appended to a copy of the page: it checks what the page's own code shows after the scrubber moves.
PROBE = """<script>
(function () {
  const expect = %s, view = window.dlordView, scrub = document.getElementById("scrub"), out = {checks: [], shown: []};
  out.frames = view.frames;
  expect.clips.forEach((e, i) => {
    out.checks.push(["frames " + i, view.clips[i].frames === e.frames]);
    out.checks.push(["joints " + i, JSON.stringify(view.clips[i].joints) === JSON.stringify(e.joints)]);
    out.checks.push(["label " + i, view.clips[i].label === e.label]);
  });
  for (const k of expect.scrub_to) {
    scrub.value = String(k);
    scrub.dispatchEvent(new Event("input"));
    out.checks.push(["scrubber " + k, Number(scrub.value) === k]);
    expect.clips.forEach((e, i) => {
      const at = view.shown(i, e.joint);
      out.shown.push({k, clip: i, frame: view.clipFrame(i), at, scale: view.clips[i].metresPerUnit});
    });
  }
  const pre = document.createElement("pre");
  pre.id = "probe";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
})();
</script>"""


def test_page_in_a_browser_shows_every_clip_where_the_files_say(tmp_path):
    motions = [formats.read(p) for p in (BANDAI, XIA, MHAD)]
    page = tmp_path / "view.html"
    labels = ["raise hand", "neutral", "MHAD </script>"]
    info = write_view(motions, page, labels=labels)
    assert info["clips"] == 3 and page.stat().st_size < 1.5e6
    html = page.read_text()
    assert "http://" not in html.split("<script", 1)[1] and "https://" not in html  # nothing fetched at view time
    assert html.count("</script>") == 2  # a label cannot end the data early
    assert "<title>dlord view: raise hand | neutral | MHAD &lt;/script&gt;</title>" in html

    kept = []
    for motion in motions:
        markers = static_root_markers(motion.positions, motion.parents)
        kept.append([n for n, m in zip(motion.joint_names, markers) if not m])
    assert "joint_Root" not in kept[0] and len(kept[0]) == motions[0].n_joints - 1  # the static root is left out
    chosen = ["Hand_L", "LeftHand", "LeftFoot"]
    global_fps = max(m.fps for m in motions)
    scrub_to = [0, 17, info["frames"] - 1]
    expect = {"clips": [{"frames": m.n_frames, "joints": names, "joint": names.index(j), "label": label}
                        for m, names, j, label in zip(motions, kept, chosen, labels)], "scrub_to": scrub_to}
    probe = tmp_path / "probe.html"
    probe.write_text(html.replace("</body>", PROBE % json.dumps(expect).replace("<", "\\u003c") + "</body>"))
    dom = run_browser(tmp_path, "--dump-dom", probe.as_uri())
    found = re.search(r'<pre id="probe">(.*?)</pre>', dom, re.S)
    assert found, f"the page did not run in the browser: {dom[-500:]}"
    result = json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert result["frames"] == info["frames"]
    failed = [name for name, ok in result["checks"] if not ok]
    assert not failed and len(result["checks"]) == 3 * 3 + len(scrub_to)
    assert len(result["shown"]) == 3 * len(scrub_to)
    for shown in result["shown"]:
        motion = motions[shown["clip"]]
        frame = min(motion.n_frames - 1, round(shown["k"] / global_fps * motion.fps))
        assert shown["frame"] == frame
        j = motion.joint_names.index(chosen[shown["clip"]])
        want = expected_metres(motion, shown["scale"])[frame, j]
        np.testing.assert_allclose(shown["at"], want, atol=1e-3)  # within 1 mm
    assert result["shown"][0]["scale"] == 0.01  # the Bandai-Namco clip is in cm


def test_screenshot_shows_the_figures(tmp_path):
    page = tmp_path / "view.html"
    write_view([formats.read(BANDAI), formats.read(XIA)], page, labels=["raise hand", "neutral"])
    shot = tmp_path / "shot.png"
    run_browser(tmp_path, "--window-size=900,420", f"--screenshot={shot}", page.as_uri() + "#frame=20")
    assert shot.exists(), "the browser wrote no screenshot"
    rgb = np.asarray(Image.open(shot).convert("RGB")).astype(np.int16)
    assert rgb.shape[:2] == (420, 900)
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50  # not blank: figures, grid, text, controls
    figures = rgb[:360]  # above the control bar
    for colour in (plotstyle.LEFT, plotstyle.RIGHT):  # both body sides drawn, in both panels
        target = np.array(plotstyle.hex_to_rgba(colour)[:3]) * 255
        near = np.all(np.abs(figures - target) <= 20, axis=-1)
        assert near[:, :450].sum() > 30 and near[:, 450:].sum() > 30


def test_quantized_positions_decode_within_half_a_step():
    rng = np.random.default_rng(0)
    positions = rng.normal(size=(7, 4, 3)) * np.array([3.0, 0.5, 1.0])
    positions[2, 1] = np.nan
    data, low, step = quantize(positions)
    codes = np.frombuffer(base64.b64decode(data), "<u2").reshape(7, 4, 3)
    assert np.all(codes[2, 1] == MISSING) and codes[np.isfinite(positions)].max() <= MISSING - 1
    decoded = np.asarray(low) + codes * np.asarray(step)
    ok = np.isfinite(positions)
    assert np.max(np.abs(decoded[ok] - positions[ok])) <= 0.5 * max(step) + 1e-12
    finite = positions[ok.all(axis=-1)]
    np.testing.assert_allclose(step, np.ptp(finite, axis=0) / 65534)  # one step is the range over 65534 codes


def test_document_trail_markers_and_bad_inputs(tmp_path):
    motions = [formats.read(XIA), formats.read(MARKERS)]
    doc = view_document(motions)
    xia, markers = doc["clips"]
    assert xia["joints"][xia["trail"]] == "LeftFoot" and markers["bones"] == [] and markers["trail"] == -1
    assert doc["fps"] == motions[0].fps and doc["frames"] == round(motions[1].duration * motions[0].fps) + 1
    assert markers["metres_per_unit"] == 0.001 and markers["units"] == "mm"
    (only,) = view_document([motions[0]], trail="RightHand")["clips"]
    assert only["joints"][only["trail"]] == "RightHand"
    with pytest.raises(FormatError, match="no joint 'Tail'"):
        view_document([formats.read(XIA)], trail="Tail")
    with pytest.raises(FormatError, match="2 labels for 1 inputs"):
        view_document([formats.read(XIA)], labels=["a", "b"])
    out = tmp_path / "v.html"
    out.write_text("earlier")
    with pytest.raises(FormatError):
        write_view([formats.read(XIA)], out, trail="Tail")
    assert out.read_text() == "earlier"  # a failed write leaves the earlier output alone


def test_cli_view(tmp_path):
    out = tmp_path / "v.html"
    result = CliRunner().invoke(cli, ["view", str(XIA), str(BANDAI), "-o", str(out), "--labels", "a | b"])
    assert result.exit_code == 0, result.output
    assert out.exists() and '"label":"a"' in out.read_text() and str(out) in result.stdout
    bad = CliRunner().invoke(cli, ["view", str(XIA), "-o", str(tmp_path / "v.png")])
    assert bad.exit_code == 1 and "must be an .html file" in bad.output
    missing = CliRunner().invoke(cli, ["view", str(tmp_path / "nope.bvh"), "-o", str(tmp_path / "m.html")])
    assert missing.exit_code == 1 and f"dlord: error: {tmp_path / 'nope.bvh'}" in missing.output


def test_stylize_view_writes_style_content_and_output(tmp_path):
    """`stylize --view` writes the page of style | content | output beside the output file."""
    from click.testing import CliRunner

    from dlord.cli.main import cli

    examples = ROOT / "examples" / "data"
    out, page = tmp_path / "out.bvh", tmp_path / "out.html"
    result = CliRunner().invoke(cli, ["stylize", "--style", str(examples / "neutral_jump.bvh"), "--content",
                                      str(examples / "proud_walk.bvh"), "-o", str(out), "--view", str(page), "-q"])
    assert result.exit_code == 0, result.output
    html = page.read_text()
    assert "style: neutral_jump" in html and "content: proud_walk" in html and '"output"' in html
    bad = CliRunner().invoke(cli, ["stylize", "--pairs", str(tmp_path / "p.txt"), "--view", str(page)])
    assert bad.exit_code != 0 and "--view" in bad.output
