"""Markdown and JSON output of `python -m parity.statistics` results."""

import json
import math
import os
import sys

import numpy as np

PAIRED_NOTE = (
    "\\* Continuous paired differences are float32 rounding where the discrete outcome is "
    "the same; their Wilcoxon test detects any systematic rounding bias, however small, so "
    "it is not counted in 'smallest p (paired)', which covers the discrete outcomes only."
)


def _ci(t) -> str:
    return f"{t['diff']:+.4g} [{t['ci95'][0]:+.3g}, {t['ci95'][1]:+.3g}]"


def independent_rows(t: dict, label_b: str) -> list[str]:
    c = t["crashed"]
    rows = [
        f"| crash rate | {c['rate_a']:.4f} | {c['rate_b']:.4f} | {_ci(c)} | "
        f"z-test p={c['p_z']:.3g}; Fisher p={c['p_fisher']:.3g} |"
    ]
    for k, label in (("length", "episode length [steps]"), ("lane_changes", "lane changes")):
        s = t[k]
        rows.append(
            f"| {label} | {s['mean_a']:.3f} | {s['mean_b']:.3f} | {_ci(s)} | KS p={s['p_ks']:.3g}; "
            f"MW p={s['p_mannwhitney']:.3g}; chi2 p={s['chi2']['p']:.3g} ({s['chi2']['dof']} dof) |"
        )
    for k, label in (
        ("mean_speed", "mean speed / episode [m/s]"),
        ("mean_headway", "mean headway / episode [m]"),
        ("return", "return"),
    ):
        s = t[k]
        rows.append(
            f"| {label} | {s['mean_a']:.3f} | {s['mean_b']:.3f} | {_ci(s)} | KS p={s['p_ks']:.3g} |"
        )
    for k, label in (
        ("speed_steps", "per-step speed hist."),
        ("headway_steps", "per-step headway hist."),
    ):
        s = t[k]
        h, q = s["chi2_descriptive"], s["chi2_permutation"]
        rows.append(
            f"| {label} | mean {s['mean_a']:.3f} (n={s['n_a']}) | mean {s['mean_b']:.3f} "
            f"(n={s['n_b']}) | TV dist. {h['tv_distance']:.4f} | episode-permutation chi2 "
            f"p={q['p']:.3g}; naive chi2 p={h['p']:.3g} ({h['dof']} dof, descriptive) |"
        )
    head = (
        f"| statistic | float32 | {label_b} | difference (95% CI) | two-sample tests |\n"
        "|---|---|---|---|---|"
    )
    return [head, *rows]


def paired_rows(p: dict, label_b: str, label_a: str = "float32") -> list[str]:
    c = p["crashed"]
    rows = [
        f"| episodes with same crash / length / lane changes / all three | "
        f"{p['same_crashed']:.4f} / {p['same_length']:.4f} / {p['same_lane_changes']:.4f} / "
        f"{p['same_all']:.4f} | |",
        f"| crash flag: {label_a} only / {label_b} only | {c['only_a']} / {c['only_b']}; "
        f"diff {_ci(c)} | McNemar exact p={c['p_mcnemar_exact']:.3g} |",
    ]
    for k, label in (
        ("length", "length"),
        ("lane_changes", "lane changes"),
        ("mean_speed", "mean speed*"),
        ("mean_headway", "mean headway*"),
        ("return", "return*"),
    ):
        s = p[k]
        rows.append(
            f"| paired diff. {label} | {_ci(s)}; max abs {s['max_abs_diff']:.3g} | "
            f"Wilcoxon p={s['p_wilcoxon']:.3g} |"
        )
    head = f"| paired ({label_a} vs {label_b}, n={p['n']}) | value | test |\n|---|---|---|"
    return [head, *rows]


def to_markdown(result: dict) -> str:
    meta = result["meta"]
    lines = [
        "# float32 statistical equivalence (random policy)",
        "",
        f"`{meta['command']}`: {meta['episodes']} episodes per config and run, seed "
        f"{meta['seed']}, jax {meta['jax']}, total wall {meta['wall_s']:.0f} s. float32 uses "
        "the `jax.random` reset; float64 (independent keys) stands in for highway-env "
        "(within ~1e-11 m of it over full episodes). Differences are float32 - float64. "
        "Per-step histograms: the naive chi-square treats correlated steps as independent "
        "(descriptive only); the episode-permutation chi-square (whole episodes reassigned "
        "between the samples) is the valid test. See `parity/statistics.py` for the definitions.",
        "",
        "| config | crash rate f32 / f64 | mean length f32 / f64 | lane changes f32 / f64 "
        "| smallest p (two-sample) | smallest p (paired) | same outcome (paired) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in result["configs"].items():
        a, b = r["summary"]["f32"], r["summary"]["f64"]
        lines.append(
            f"| {name} | {a['crash_rate']:.4f} / {b['crash_rate']:.4f} | "
            f"{a['mean_length']:.2f} / {b['mean_length']:.2f} | "
            f"{a['mean_lane_changes']:.3f} / {b['mean_lane_changes']:.3f} | "
            f"{r['min_p_independent']:.3g} | {r['min_p_paired']:.3g} | "
            f"{r['paired']['same_all']:.4f} |"
        )
    for name, r in result["configs"].items():
        lines += ["", f"## {name}", "", "float32 vs float64 (independent resets and actions):", ""]
        lines += independent_rows(r["independent"], "float64")
        lines += ["", "float32 vs float64 from the same initial states and actions:", ""]
        lines += paired_rows(r["paired"], "float64")
        lines += ["", PAIRED_NOTE]
    for name, hw in result.get("highway_env", {}).items():
        n = hw["episodes"]
        lines += [
            "",
            f"## Direct check against highway-env: {name}, {n} episodes",
            "",
            f"Real highway-env, seeds 0..{n - 1}, random actions ({hw['wall_s']:.0f} s).",
        ]
        if "independent_f32" in hw:
            lines += ["", "jaxhighway float32 (the sample above) vs highway-env:", ""]
            lines += independent_rows(hw["independent_f32"], "highway-env")
        for tag, label in (("paired_f32", "float32"), ("paired_f64", "float64")):
            lines += [
                "",
                f"jaxhighway {label} from `reset_from_highway_seed(seed)` with the "
                "same actions vs highway-env (paired):",
                "",
            ]
            lines += paired_rows(hw[tag], "highway-env", f"jaxhighway {label}")
    return "\n".join(lines) + "\n"


def to_jsonable(x):
    if isinstance(x, dict):
        return {k: to_jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return x


# --------------------------------------------------------------------------- main


def command_line(module: str, argv: list[str] | None) -> str:
    """The command that produced a result, as `python -m <module> <args>`."""
    return f"python -m {module} " + " ".join(argv if argv is not None else sys.argv[1:])


def write_results(out_dir: str, name: str, result: dict, markdown: str) -> None:
    """Print `markdown` and write `<out_dir>/<name>.json` (via `to_jsonable`) and `.md`."""
    print(markdown)
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, f"{name}.json"), "w") as f:
        json.dump(to_jsonable(result), f, indent=1)
    with open(os.path.join(out_dir, f"{name}.md"), "w") as f:
        f.write(markdown)
