"""The paper's names for its procedures, in one place (paper Tables 1, 4 and 5).

A column of the single-domain baseline is "Single domain", SAL at equal shares is
"FK&MW(50/50)" (the domains' short names, the last registered first, and their equal shares),
SAL under a ``high-<domain>`` ratio is "High" and that domain's short name ("High FK",
"High MW"): the names of the paper's Tables 4 and 5. The paper's Table 1 calls the first two
"Single env" and "SAL (MTA)"; every report here, Table 1 included, uses one name per procedure,
those of Tables 4 and 5, so that a column reads the same in every table, curve and study
report. The manual alignment is "MTA" ("manual task alignment", Table 1). Any other procedure
is named "arch / alignment / ratio". Domain short names come from the registry
(`salctl.envs.registry.Domain.short`).

The reports name their columns with these, and so does a run's TensorBoard log
(`salctl.tensorboard`), which is why they live below both (`salctl.reports.names` re-exports
them).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from salctl.archs import ARCHS
from salctl.envs.registry import DOMAINS
from salctl.ratio import EQUAL

__all__ = ["MANUAL", "METHOD", "alignment_short", "equal_name", "procedure_label", "run_label",
           "shared_settings"]

METHOD = "sal"
"""The paper's method (Figure 1): the architecture its names are for."""
MANUAL = "manual"
"""The paper's manual task alignment (section 4.4): Table 1's SAL column."""
ALIGNMENT_NAMES = {MANUAL: "MTA"}
SINGLE = "Single domain"


def alignment_short(alignment: str) -> str:
    """``manual`` -> ``MTA`` (the paper's name); a YAML path -> its file stem; others as is."""
    if alignment.startswith("auto"):
        return alignment
    if alignment in ALIGNMENT_NAMES:
        return ALIGNMENT_NAMES[alignment]
    if "/" in alignment or alignment.endswith((".yaml", ".yml")):
        return Path(alignment).stem
    return alignment


def equal_name(domains: Sequence[str]) -> str:
    """``FK&MW(50/50)`` for Meta-World and the kitchen: short names, last registered first.
    Fewer than two domains (a SAL run on one domain's tasks) get the first two registered
    domains' name, the paper's pairing."""
    if len(domains) < 2:
        domains = list(DOMAINS)[:2]
    order = [d for d in reversed(DOMAINS) if d in domains]
    share = f"{100 / max(len(order), 1):.3g}"
    return "&".join(DOMAINS[d].short for d in order) + f"({'/'.join([share] * len(order))})"


def procedure_label(arch: str, alignment: str, ratio: str, domains: Sequence[str] = (),
                    *, show_alignment: bool = False) -> str:
    """A column label like the paper's, from a procedure's arch, alignment, ratio and the
    domains its runs trained; with ``show_alignment`` (several alignments among the SAL
    columns shown) SAL names are followed by the alignment, e.g. "FK&MW(50/50) (MTA)"."""
    spec = ARCHS.get(arch)
    if spec is not None and spec.single_domain:
        return SINGLE
    if arch == METHOD:
        base = None
        if ratio == EQUAL:
            base = equal_name(domains)
        elif ratio.startswith("high-") and ratio.removeprefix("high-") in DOMAINS:
            base = f"High {DOMAINS[ratio.removeprefix('high-')].short}"
        if base is not None:
            shown = show_alignment or alignment.startswith("auto")  # inferred: always named
            return f"{base} ({alignment_short(alignment)})" if shown else base
    return f"{arch} / {alignment_short(alignment)} / {ratio}"


def run_label(run: dict, show_alignment: bool = False) -> str:
    """The procedure label of a run (`procedure_label`: "FK&MW(50/50)",
    "High FK", "Single domain", "pad-max / MTA / 50-50") from its stored config and the domains
    of its tasks, as the reports' columns are named (salctl/reports/selection.py)."""
    cfg = run.get("config") or {}
    alignment = cfg.get("alignment") or run["alignment"]
    if alignment == "auto":  # an inferred alignment is named by its method
        alignment = f"auto: {cfg.get('train', {}).get('infer_method', 'transfer')}"
    trained = {t.split("/", 1)[0] for t in run.get("tasks", ())}
    domains = [d for d in DOMAINS if d in trained]
    return procedure_label(run["arch"], alignment, run["ratio"], domains,
                           show_alignment=show_alignment)


def shared_settings(labels: list[str]) -> tuple[list[str], str]:
    """Column labels without the settings every one of them has (a label's ``, ``-separated
    parts after its name), and those settings joined ("" if none): what a table, a legend or
    a comparison says once above its columns instead of in each. One label keeps its
    settings."""
    parts = [label.split(", ") for label in labels]
    common = set.intersection(*(set(p[1:]) for p in parts)) if len(parts) > 1 else set()
    names = [", ".join(q for j, q in enumerate(p) if j == 0 or q not in common) for p in parts]
    shared = ", ".join(q for q in parts[0][1:] if q in common) if parts else ""
    return names, shared
