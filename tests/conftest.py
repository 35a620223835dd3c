"""Shared by the store and designkit tests (tests/database, tests/designkit)."""


def synthetic_provenance(physics_version: int) -> dict:
    """Provenance of synthetic runs: fixed (engine "0.0-test", commit 0…0, clean), so that no test depends on
    the state of the work tree."""
    return {"engine_version": "0.0-test", "physics_version": physics_version, "git_commit": "0" * 40,
            "git_dirty": False}
