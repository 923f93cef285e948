"""The plain loop moved into the library (`dexter_drake.exploration_loop`); kept for the
benchmarks and tests that import it from here."""

from dexter_drake.exploration_loop import run_trial_plain  # noqa: F401
