"""The architectures side by side at a preset: layers and parameter counts of actor and critics.

    .venv/bin/python bench/archs.py [--config paper] [--json]

Every multi-domain architecture on all twenty tasks with its default alignment (the manual
one), the single-domain baseline on each domain with one-hot task IDs. Printed, not tested; the
README's architecture table comes from here.
"""

from __future__ import annotations

import argparse
import json

import torch

from salctl.alignments import load_alignment
from salctl.archs import ARCHS, default_alignment
from salctl.envs.registry import DOMAINS, all_task_keys
from salctl.networks import Actor, DomainSpec, TwinQ
from salctl.presets import load_config


def specs(keys, alignment: str) -> tuple[list[DomainSpec], int]:
    slots = load_alignment(alignment).one_hot_index(keys)
    out = []
    for d in DOMAINS.values():
        mine = tuple(k for k in keys if k in d.task_keys())
        if mine:
            out.append(DomainSpec(d.name, d.obs_dim, d.action_dim, d.goal_dim, mine,
                                  tuple(slots[k] for k in mine)))
    return out, len(set(slots.values()))


def count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="paper")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    net = load_config(args.config).net
    rows = []
    for arch, spec in ARCHS.items():
        task_sets = ([d.task_keys() for d in DOMAINS.values()] if spec.single_domain
                     else [all_task_keys()])
        for keys in task_sets:
            domains, n_ids = specs(keys, default_alignment(arch))
            actor = Actor(domains, n_ids, arch, net, torch.Generator().manual_seed(0))
            critics = sum(
                count(TwinQ(d.obs_dim + n_ids + d.action_dim, net.critic_hidden, d.n_tasks,
                            torch.Generator().manual_seed(0)))
                for d in domains
            )
            rows.append({
                "arch": arch, "domains": [d.name for d in domains], "one_hot_ids": n_ids,
                "actor_parameters": count(actor), "critic_parameters": critics,
            })
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("| arch | domains | one-hot IDs | actor parameters | critic parameters |")
    print("|---|---|---:|---:|---:|")
    for r in rows:
        print(f"| {r['arch']} | {'+'.join(r['domains'])} | {r['one_hot_ids']} | "
              f"{r['actor_parameters']:,} | {r['critic_parameters']:,} |")


if __name__ == "__main__":
    main()
