"""`dlord evaluate`: the paper's measurements on a cache, with the copy baselines in the same report."""
from __future__ import annotations

import json

import click

from .ui import SMOOTH, FiniteFloatRange, UserError, compute_options, folder_not_stdout, progress, user_errors, warn


def parse_pairs(value: str) -> int | None:
    """'all' -> None (every pair), else a positive count."""
    if value.lower() == "all":
        return None
    try:
        count = int(value)
    except ValueError:
        raise UserError(f"--pairs: expected 'all' or a positive number, got '{value}'") from None
    if count < 1:
        raise UserError(f"--pairs: expected 'all' or a positive number, got '{value}'")
    return count


def parse_compare(values: tuple[str, ...], resolve) -> dict:
    """('lord=a.dlord', 'b.dlord') -> {'lord': path a, 'compare': path b}; names must be unique."""
    named = {}
    for k, value in enumerate(values):
        name, sep, path = value.partition("=")
        if not sep or not name or "/" in name or path == "":
            name, path = ("compare" if k == 0 else f"compare_{k + 1}"), value
        if name in named:
            raise UserError(f"--compare: the name '{name}' is given twice")
        named[name] = resolve(path)
    return named


@click.command()
@click.argument("cache", type=click.Path(dir_okay=False))
@click.option("--model", metavar="FILE", help="Model bundle (.dlord). Default: $DLORD_MODEL or the built-in model.")
@click.option("--split", default="test", show_default=True, help="Split whose clips are reconstructed and paired.")
@click.option("--report", "report_dir", metavar="DIR", default="report", show_default=True, callback=folder_not_stdout,
              help="Folder for report.json, report.md, the PNGs and the cached classifiers.")
@click.option("--pairs", default="all", show_default=True, metavar="all|N",
              help="Transfer pairs (style A, content B, different classes): all, or N drawn with --seed.")
@click.option("--samples", type=click.IntRange(1), default=4, show_default=True,
              help="AU samples per pair: the diversity measure, and the headline figures of every draw "
                   "(mean, min and max over the draws).")
@click.option("--compare", "compare", metavar="[NAME=]FILE", multiple=True,
              help="Another model scored on the same pairs, reported as NAME (default: compare, compare_2, ...); "
                   "repeat it, e.g. --compare lord=runs/lord/model.dlord --compare paper=runs/paper/model.dlord.")
@click.option("--smooth", type=SMOOTH, default="auto", show_default=True,
              help="Temporal smoothing of the outputs, as `dlord stylize --smooth` (auto = the model's own; 0 = raw).")
@click.option("--transfer", type=click.Choice(["auto", "decode", "residual"]), default="auto", show_default=True,
              help="How the outputs are made, as `dlord stylize --transfer` (every model of the run).")
@click.option("--strength", type=FiniteFloatRange(0, 10), default=1.0, show_default=True,
              help="Style strength, as `dlord stylize --strength` (every model of the run).")
@click.option("--guidance", type=FiniteFloatRange(0, 10), default=1.0, show_default=True,
              help="Class guidance, as `dlord stylize --guidance` (every model of the run).")
@click.option("--au", type=click.Choice(["sample", "content", "zero"]), default="sample", show_default=True,
              help="AU code of the transfer pairs' outputs, as `dlord stylize --au`: sampled (a new take, one per "
                   "--samples draw), the content clip's own, or zero (every model of the run).")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the drawn pairs (--pairs N), the AU samples and the judges' random proportions.")
@compute_options
@click.option("--json", "as_json", is_flag=True, help="Print report.json on stdout instead of the headline table.")
@click.option("-q", "--quiet", is_flag=True, help="No progress messages.")
@user_errors
def command(cache, model, split, report_dir, pairs, samples, compare, smooth, transfer, strength, guidance, au, seed,
            device, threads, as_json, quiet):
    """Reconstruction, disentanglement and transfer quality of MODEL on CACHE.

    \b
      dlord evaluate xia.h5 --model run/model.dlord --report eval/ --pairs 200
    """
    from dlord.models.device import resolve_device, set_threads
    from dlord.models.evaluate import evaluate, headline
    from dlord.models.engine import resolve_model

    torch_device = resolve_device(device)
    set_threads(threads)
    asked = parse_pairs(pairs)
    with progress(quiet=quiet, transient=True) as bar:  # (the judges' training, the transfer: minutes each)
        tasks = {}

        def advanced(step, done, total):
            if step not in tasks:
                tasks[step] = bar.add_task(step, total=total, info="")
            bar.update(tasks[step], completed=done)

        report = evaluate(cache, resolve_model(model), report_dir, split=split, pairs=asked, seed=seed,
                          compare=parse_compare(compare, resolve_model), samples=samples,
                          smooth=None if smooth == "auto" else smooth, transfer=transfer, strength=strength, au=au,
                          guidance=guidance, device=str(torch_device),
                          log=(lambda text: None) if quiet else (lambda text: warn(text)), progress=advanced)
    if asked is not None and report["pairs"] < asked:  # (a small split: every pair it has, said)
        warn(f"--pairs {asked}: the {split} split has {report['pairs_total']} pairs; all {report['pairs']} are scored")
    for name, how in report["disentanglement"]["probes"].items():  # (a probe not measured: why)
        if report["disentanglement"][name] is None:
            warn(f"warning: {cache}: the {name} probe is {how}")
    if as_json:
        click.echo(json.dumps(report, indent=2))
        return
    click.echo("\n".join(headline(report)))
    r = report["reconstruction"]
    click.echo(f"\nreconstruction MPJPE {r['mpjpe']:.4g} {r['units']}, bone variance ratio "
               f"{r['bone_var_ratio'] if r['bone_var_ratio'] is None else round(r['bone_var_ratio'], 3)}; "
               f"report: {report_dir}/report.md")
