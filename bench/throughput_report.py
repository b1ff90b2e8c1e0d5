"""Hardware description and Markdown tables of `bench/env_throughput.py`'s report."""

from __future__ import annotations

import os
import platform
from typing import Any

import jax
import numpy as np
from accelerator import memory_cell

import jaxhighway


def hardware_info() -> dict[str, Any]:
    """CPU model, core counts, load and software versions of this run."""
    cpu_model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu_model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    versions = {"python": platform.python_version(), "numpy": np.__version__}
    for module in ("jaxlib", "highway_env", "gymnasium", "envpool"):
        try:
            versions[module] = __import__(module).__version__
        except (ImportError, AttributeError):
            versions[module] = None
    return {
        "cpu_model": cpu_model,
        "cpu_count": os.cpu_count(),
        "usable_cores": usable,
        "jax_version": jax.__version__,
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "device_kind": jax.devices()[0].device_kind,
        "jaxhighway_version": jaxhighway.__version__,
        "versions": versions,
        "platform": platform.platform(),
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "compiler_options": jaxhighway.compiler_options(),
        "load_avg_start": load_avg(),
    }


def load_avg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def hardware_line(hw: dict[str, Any]) -> str:
    return (
        f"{hw['cpu_model']}, {hw['usable_cores']} cores "
        f"(os.cpu_count={hw['cpu_count']}), jax {hw['jax_version']} "
        f"(backend {hw['jax_backend']}), load avg {hw['load_avg_start']}"
    )


def _fmt_rate(x: float | None) -> str:
    return "n/a" if x is None else f"{x:,.1f}"


def peer_name(simulator: str, version: str | None) -> str:
    """``highway-env``, ``envpool 1.2.5`` (project venv), ``envpool 1.2.7 (side venv)``."""
    if simulator == "highway-env":
        return simulator
    name = "envpool" if version is None else f"envpool {version}"
    return f"{name} (side venv)" if simulator == "envpool-side" else name


def _side_line(side: dict[str, Any] | None) -> str:
    if not side or not side.get("envpool_version"):
        return ""
    return f"; envpool {side['envpool_version']} in the side venv `{side['python']}`"


def _layout(report: dict[str, Any]) -> str:
    """How the batch was laid out on the devices (one phrase)."""
    args, hw = report["args"], report["hardware"]
    if args.get("path") == "accelerator":
        return (
            f"the whole batch on one `{hw['jax_backend']}` device in one piece (accelerator "
            f"path, `bench/accelerator.py`); XLA's default compiler options"
        )
    return (
        f"split across {args['cpu_devices']} CPU host device(s) with `shard_map` "
        f"where num_envs divides, each in sequential chunks of {args['chunk_envs']} envs "
        f"(`jaxhighway.cpu`; XLA_FLAGS `{hw['xla_flags']}`); jit compiler options "
        f"`{hw.get('compiler_options')}` (`jaxhighway.compiler_options()`)"
    )


def tables(report: dict[str, Any], case_labels: dict[str, str], ratio_num_envs: int) -> str:
    """The results as Markdown tables (also readable as plain text)."""
    hw = report["hardware"]
    lines = [
        "# jaxhighway env throughput",
        "",
        f"- CPU: {hw['cpu_model']}, {hw['usable_cores']} usable cores "
        f"(os.cpu_count = {hw['cpu_count']})",
        f"- jax {hw['jax_version']} (jaxlib {hw['versions'].get('jaxlib')}), backend "
        f"`{hw['jax_backend']}`, devices {', '.join(hw['jax_devices'])} "
        f"({hw.get('device_kind')})",
        f"- highway-env {hw['versions'].get('highway_env')}, envpool "
        f"{hw['versions'].get('envpool')} (project venv), python {hw['versions']['python']}"
        + _side_line(report.get("envpool_side")),
        f"- load average at start {hw['load_avg_start']}, at end {hw.get('load_avg_end')}",
        f"- median of {report['args']['repeats']} timed runs; random actions, auto-reset "
        f"included; one jitted `lax.scan` of T steps over `vmap`-ed envs, " + _layout(report),
        f"- total wall time {report['total_wall_s']:.0f} s",
        "",
        "## jaxhighway",
        "",
        "| env | num_envs | T | env-steps/s | min | max | wall s/run | compile s "
        "| episodes done | memory MiB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in report["jaxhighway"]:
        lines.append(
            f"| {case_labels[r['env']]} | {r['num_envs']} | {r['steps']} "
            f"| {_fmt_rate(r['env_steps_per_s'])} | {_fmt_rate(r['env_steps_per_s_min'])} "
            f"| {_fmt_rate(r['env_steps_per_s_max'])} | {r['wall_s']:.3f} "
            f"| {r['compile_s']:.1f} | {r['episodes_finished_in_timed_runs']} "
            f"| {memory_cell(r.get('memory'))} |"
        )
    lines += [
        "",
        "memory MiB: XLA's temporaries of the compiled rollout / the carried states and "
        "observations [/ the device allocator's peak, where the device reports one]",
    ]
    if report["peers"]:
        lines += [
            "",
            "## Peers",
            "",
            "| simulator | env | setup | env-steps/s | env-steps/run | wall s/run |",
            "|---|---|---|---:|---:|---:|",
        ]
        for p in report["peers"]:
            name = peer_name(p["simulator"], p.get("envpool_version"))
            name += f" {p['task']}" if "task" in p else ""
            if p["env_steps_per_s"] is None:
                why = "failed" if "exited with" in p.get("error", "") else "not installed"
                lines.append(f"| {name} | {case_labels[p['env']]} | {p['setup']} | {why} | | |")
                continue
            lines.append(
                f"| {name} | {case_labels[p['env']]} | {p['setup']} "
                f"| {_fmt_rate(p['env_steps_per_s'])} | {p['num_steps']} | {p['wall_s']:.2f} |"
            )
    if report["ratios"]:
        lines += [
            "",
            f"## Ratios at {ratio_num_envs} envs",
            "",
            "| env | jaxhighway / peer | jaxhighway env-steps/s | peer env-steps/s "
            "| ratio | target | met |",
            "|---|---|---:|---:|---:|---:|---|",
        ]
        for q in report["ratios"]:
            target = "" if q["target"] is None else f">= {q['target']:g}x"
            met = {None: "", True: "yes", False: "**no**"}[q["meets_target"]]
            lines.append(
                f"| {case_labels[q['env']]} | jaxhighway / "
                f"{peer_name(q['peer'], q.get('peer_version'))} ({q['peer_setup']}) "
                f"| {_fmt_rate(q['jaxhighway_env_steps_per_s'])} "
                f"| {_fmt_rate(q['peer_env_steps_per_s'])} | {q['ratio']:,.1f}x "
                f"| {target} | {met} |"
            )
    return "\n".join(lines) + "\n"
