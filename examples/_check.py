"""The examples' checks: an exception when a claim fails, not ``assert``
(which ``python -O`` removes).  Each example imports it from its own folder."""


def check(ok, what: str) -> None:
    """Stop the example with "check failed: <what>" (exit status 1) unless ``ok``."""
    if not ok:
        raise SystemExit(f"check failed: {what}")
