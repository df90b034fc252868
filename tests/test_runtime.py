"""The numpy inference runtime: the same outputs as the torch modules, bundles read without torch and without
running code, and `dlord stylize` in a process that never imports torch."""
from __future__ import annotations

import dataclasses
import io
import pickle
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest
import torch

from dlord import formats
from dlord.formats.errors import FormatError
from dlord.models.bundle import load_bundle
from dlord.models.bundle_file import read_torch_zip
from dlord.models.engine import DEFAULT_MODEL, Engine
from dlord.models.runtime import NumpyBackend, TorchBackend, TorchRandn, choose_runtime
from dlord.models.stylizer import Stylizer

from conftest import ROOT

DATA = ROOT / "examples" / "data"
TOLERANCE = 1e-4  # of the body height


@pytest.fixture(scope="module")
def bundle():
    return load_bundle(DEFAULT_MODEL)


def _engines():
    return Engine.load(None, runtime="numpy"), Engine.load(None, runtime="torch")


def test_the_runtime_is_chosen_automatically_and_overridable(monkeypatch):
    monkeypatch.delenv("DLORD_RUNTIME", raising=False)
    assert choose_runtime(None, "auto") == "numpy" and choose_runtime(None, "cuda") == "torch"
    assert choose_runtime("torch", "cpu") == "torch"
    monkeypatch.setenv("DLORD_RUNTIME", "torch")
    assert choose_runtime(None, "cpu") == "torch" and isinstance(Engine.load(None).backend, TorchBackend)
    monkeypatch.setenv("DLORD_RUNTIME", "fast")
    with pytest.raises(FormatError, match="DLORD_RUNTIME=fast"):
        choose_runtime(None, "cpu")
    with pytest.raises(FormatError, match="--device cuda"):
        choose_runtime("numpy", "cuda")


@pytest.mark.parametrize("au,samples", [("sample", 1), ("sample", 3), ("content", 1), ("zero", 2)])
def test_stylize_through_numpy_equals_torch(au, samples):
    """The demo pair (`make demo`) stylized by both backends: the same positions within 1e-4 of the body height
    before the feet are locked; locked, the same contacts but for a frame a 1e-5 difference moves across the
    detector's threshold (the locked frames then differ there, 0.2 of 24 units over 5 frames, measured)."""
    style, content = formats.read(DATA / "neutral_jump.bvh"), formats.read(DATA / "proud_walk.bvh")
    outputs, locked = [], []
    for engine in _engines():
        job = ([engine.prepare(style)], None, engine.prepare(content))
        outputs.append(Stylizer(engine, fix_feet=False).stylize([job], au=au, samples=samples, seed=5)[0])
        locked.append(Stylizer(engine).stylize([job], au=au, samples=samples, seed=5)[0])
    height = np.ptp(content.positions[0, :, "xyz".index(content.up_axis)])
    assert len(outputs[0]) == len(outputs[1]) == samples
    for fast, reference in zip(*outputs):
        assert fast.positions.shape == reference.positions.shape
        assert np.abs(fast.positions - reference.positions).max() <= TOLERANCE * height
    for fast, reference in zip(*locked):
        assert fast.positions.shape == reference.positions.shape
        assert abs(fast.feet["contact_frames"] - reference.feet["contact_frames"]) <= 2
    if au == "sample" and samples > 1:  # distinct AU draws stay distinct (the replica of torch's generator is not a constant)
        assert np.abs(outputs[0][0].positions - outputs[0][1].positions).max() > 100 * TOLERANCE * height


def test_codes_and_bodies_through_numpy_equal_torch(bundle):
    fast, reference = NumpyBackend(bundle), TorchBackend(bundle, "cpu")
    x = np.random.default_rng(0).uniform(0.3, 0.7, (3, bundle.config.frames, len(bundle.joint_names), 3))
    for ours, theirs in zip(fast.encode(x.astype(np.float32)), reference.encode(x.astype(np.float32))):
        assert ours.shape == theirs.shape and np.allclose(ours, theirs, atol=1e-5)
    c, e = bundle.table("class")[[0, 3]], bundle.table("content")[[1, 4]]
    a = bundle.table("au")[:2]
    assert np.allclose(fast.decode(c, e, a), reference.decode(c, e, a), atol=1e-5)
    for n, seed in ((1, 0), (2, 7), (9, 123)):
        assert np.allclose(fast.sample_au(n, seed), reference.sample_au(n, seed), atol=1e-5)


def test_trajectory_and_tpose_bundles_through_numpy_equal_torch(bundle):
    """The other representation and class input, on the built-in weights with made-up coder statistics."""
    rng = np.random.default_rng(1)
    channels = 3 * len(bundle.joint_names)
    weights = {**bundle.weights, "coder.mean": rng.normal(0, 0.01, (channels, 1)).astype(np.float32),
               "coder.std": rng.uniform(0.01, 0.1, (channels, 1)).astype(np.float32),
               "coder.start": rng.normal(0.5, 0.01, (2, 1)).astype(np.float32)}
    variant = dataclasses.replace(bundle, config=dataclasses.replace(bundle.config, representation="trajectory"),
                                  weights=weights, train_config={**bundle.train_config, "class_input": "tpose"})
    fast, reference = NumpyBackend(variant), TorchBackend(variant, "cpu")
    assert not variant.model.generator.decoder.squash
    clip = Engine(bundle).prepare(formats.read(DATA / "proud_walk.bvh")).normalized[None].astype(np.float32)
    for ours, theirs in zip(fast.encode(clip), reference.encode(clip)):
        assert np.allclose(ours, theirs, atol=1e-4)
    c, e, a = reference.encode(clip)
    ours, theirs = fast.decode(c, e, a), reference.decode(c, e, a)
    assert np.abs(ours - theirs).max() <= 1e-4 * np.ptp(theirs[..., 2])


def test_torch_randn_replica_matches_torch_call_after_call():
    for seed in (0, 3, 2 ** 33 + 1):
        ours, theirs = TorchRandn(seed), torch.Generator().manual_seed(seed)
        for n in (1, 2, 8, 3, 16, 17, 40, 5, 64):
            assert np.allclose(ours.randn(n), torch.randn(n, generator=theirs).numpy(), atol=1e-6)


def test_the_torch_free_reader_equals_torch_load():
    ours = read_torch_zip(DEFAULT_MODEL)
    theirs = torch.load(DEFAULT_MODEL, weights_only=True)
    assert ours["meta_json"] == theirs["meta_json"] and set(ours["tensors"]) == set(theirs["tensors"])
    for name, tensor in theirs["tensors"].items():
        assert ours["tensors"][name].dtype == tensor.numpy().dtype
        assert np.array_equal(ours["tensors"][name], tensor.numpy()), name


def test_a_bundle_in_torchs_pre_zip_format_still_loads_through_torch(bundle, tmp_path):
    old = tmp_path / "old.dlord"
    torch.save(torch.load(DEFAULT_MODEL, weights_only=True), old, _use_new_zipfile_serialization=False)
    assert not zipfile.is_zipfile(old)
    again = load_bundle(old)
    assert again.weights.keys() == bundle.weights.keys()
    assert all(np.array_equal(again.weights[k], v) for k, v in bundle.weights.items())


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (__import__("os").system, (f"touch {self.marker}",))


def _with_record(tmp_path, name: str, record: bytes):
    """A copy of the built-in bundle whose data.pkl is `record`."""
    path = tmp_path / name
    with zipfile.ZipFile(DEFAULT_MODEL) as src, zipfile.ZipFile(path, "w") as dst:
        for item in src.infolist():
            dst.writestr(item, record if item.filename.endswith("/data.pkl") else src.read(item))
    return path


def test_a_crafted_record_in_the_zip_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "pwned"
    evil = _with_record(tmp_path, "evil.dlord", pickle.dumps({"format": "dlord-bundle", "x": _Payload(marker)}, 2))
    with pytest.raises(FormatError, match="evil.dlord: refused.*system"):
        load_bundle(evil)
    assert not marker.exists()

    class _Forged(pickle.Pickler):  # a storage reference whose type is not one of torch's storage types
        def persistent_id(self, obj):
            return ("storage", "FloatStorage", "../../etc/passwd", "cpu", 4) if obj == "ref" else None

    buffer = io.BytesIO()
    _Forged(buffer, 2).dump({"format": "dlord-bundle", "tensors": {"w": "ref"}})
    with pytest.raises(FormatError, match="pid.dlord: refused"):
        load_bundle(_with_record(tmp_path, "pid.dlord", buffer.getvalue()))


def test_a_tensor_reaching_past_its_storage_is_refused(tmp_path):
    """A record may name only allowed globals and still lie about a tensor's shape: the reader checks the bounds
    instead of viewing memory past the storage."""
    small = tmp_path / "small.dlord"
    torch.save({"format": "dlord-bundle", "tensors": {"w": torch.zeros(4)}}, small)
    with zipfile.ZipFile(small) as archive:
        key = next(n for n in archive.namelist() if "/data/" in n and not n.endswith("serialization_id"))
    storage_key = key.rsplit("/", 1)[1]

    class _Liar:
        def __reduce__(self):
            return (torch._utils._rebuild_tensor_v2, ("ref", 0, (1_000_000,), (1,), False, {}))

    class _Forger(pickle.Pickler):
        def persistent_id(self, obj):
            return ("storage", torch.FloatStorage, storage_key, "cpu", 4) if obj == "ref" else None

    buffer = io.BytesIO()
    _Forger(buffer, 2).dump({"format": "dlord-bundle", "version": 1, "tensors": {"w": _Liar()}})
    lying = tmp_path / "lying.dlord"
    with zipfile.ZipFile(small) as src, zipfile.ZipFile(lying, "w") as dst:
        for item in src.infolist():
            dst.writestr(item, buffer.getvalue() if item.filename.endswith("/data.pkl") else src.read(item))
    with pytest.raises(FormatError, match="lying.dlord: not a dlord model bundle"):
        load_bundle(lying)
    assert read_torch_zip(small)["tensors"]["w"].tolist() == [0.0] * 4


def test_stylize_runs_in_a_process_that_never_imports_torch(tmp_path):
    out = tmp_path / "out.bvh"
    code = textwrap.dedent(f"""
        import sys
        from dlord.cli.main import cli
        cli(["stylize", "--style", {str(DATA / 'neutral_jump.bvh')!r}, "--content", {str(DATA / 'proud_walk.bvh')!r},
             "-o", {str(out)!r}, "-q"], standalone_mode=False)
        print("torch" in sys.modules)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120,
                          env={"PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "False" and out.exists()
