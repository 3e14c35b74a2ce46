"""The paper's names for its procedures, as the reports use them: `salctl.labels`, below the
reports so that a run's TensorBoard log names its runs without importing them."""

from salctl.labels import (
    ALIGNMENT_NAMES,
    MANUAL,
    METHOD,
    SINGLE,
    alignment_short,
    equal_name,
    procedure_label,
    run_label,
    shared_settings,
)

__all__ = ["ALIGNMENT_NAMES", "MANUAL", "METHOD", "SINGLE", "alignment_short", "equal_name",
           "procedure_label", "run_label", "shared_settings"]
