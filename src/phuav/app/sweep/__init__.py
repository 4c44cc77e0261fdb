"""Monte-Carlo sweeps of a scenario (``phuav sweep``); see :mod:`phuav.app.sweep.spec`."""

from phuav.app.sweep.spec import (
    CONVERGED_ATTITUDE_DEG,
    CONVERGED_POSITION_M,
    DaskMissingError,
    Distribution,
    SweepInterrupted,
    add_sweep_arguments,
    parse_vary,
    plot_summary,
    run_sweep,
    run_sweep_cli,
    summary_text,
)
from phuav.app.sweep.spec import (
    PAUSE_ENV as PAUSE_ENV,  # the tests' fault injection (not in __all__, as before)
)

__all__ = [
    "CONVERGED_ATTITUDE_DEG",
    "CONVERGED_POSITION_M",
    "DaskMissingError",
    "Distribution",
    "SweepInterrupted",
    "add_sweep_arguments",
    "parse_vary",
    "plot_summary",
    "run_sweep",
    "run_sweep_cli",
    "summary_text",
]
