"""``beliefbot estimate copier`` and ``beliefbot estimate pneumonia [--sequence infection|spurious|both]
[--start free|colonized|pneumonia]``."""

from __future__ import annotations

import argparse
from dataclasses import replace
from functools import partial

from beliefbot.localization.discrete.diagnosis import COPIER, PATIENT_SCENARIOS, PATIENT_STATES, patient, run_scenario


def add_parser(sub) -> None:
    parser = sub.add_parser("estimate", help="run the generic estimator on a diagnosis model, step by step")
    models = parser.add_subparsers(dest="model", metavar="MODEL", required=True)
    copier = models.add_parser("copier", help="the lab's copy machine: good or bad?")
    copier.set_defaults(func=_copier)
    p = models.add_parser("pneumonia", help="a ventilated patient, day by day: free, colonized or pneumonia?")
    p.add_argument("--sequence", choices=(*PATIENT_SCENARIOS, "both"), default="both",
                   help="infection: readings that look like one; spurious: abnormal readings that "
                        "probably are not; both (the default): one after the other")
    p.add_argument("--start", choices=PATIENT_STATES, default="free",
                   help="the state the estimator starts certain of (default free, as the lab asks)")
    p.set_defaults(func=_pneumonia)


def _copier(args: argparse.Namespace) -> int:
    run_scenario(COPIER)
    return 0


def _pneumonia(args: argparse.Namespace) -> int:
    names = tuple(PATIENT_SCENARIOS) if args.sequence == "both" else (args.sequence,)
    for k, name in enumerate(names):
        if k:
            print("\n" + "-" * 72 + "\n")
        run_scenario(replace(PATIENT_SCENARIOS[name], build=partial(patient, args.start)), show_model=k == 0)
    return 0
