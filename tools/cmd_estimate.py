"""``beliefbot estimate copier`` and ``beliefbot estimate pneumonia --sequence infection|spurious``."""

from __future__ import annotations

from beliefbot.localization.diagnosis import COPIER, PATIENT_SCENARIOS, run_scenario


def add_parser(sub) -> None:
    parser = sub.add_parser("estimate", help="run the generic estimator on a diagnosis model, step by step")
    models = parser.add_subparsers(dest="model", metavar="MODEL", required=True)
    copier = models.add_parser("copier", help="the lab's copy machine: good or bad?")
    copier.set_defaults(func=lambda args: _run(COPIER))
    patient = models.add_parser("pneumonia", help="a ventilated patient: free, colonized or pneumonia?")
    patient.add_argument("--sequence", choices=tuple(PATIENT_SCENARIOS), default="infection",
                         help="infection: readings that look like one; spurious: abnormal readings "
                              "that probably are not (default infection)")
    patient.set_defaults(func=lambda args: _run(PATIENT_SCENARIOS[args.sequence]))


def _run(scenario) -> int:
    run_scenario(scenario)
    return 0
