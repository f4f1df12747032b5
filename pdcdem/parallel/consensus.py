"""Decisions that one rank takes for all: the others wait for its verdict instead of taking
their own, so every rank goes the same way (and raises the same error) with no hang.

Used where only rank 0 may look (the output folder, its lock, free disk space): two ranks
that each looked for themselves could see the folder before and after rank 0 changed it.
"""
from __future__ import annotations


def on_root(comm, fn):
    """Collective: `fn()` on rank 0 alone; its result, or the exception it raised, on every
    rank (both must pickle)."""
    result = error = None
    if comm.Get_rank() == 0:
        try:
            result = fn()
        except Exception as e:  # noqa: BLE001 (handed to every rank, then raised there)
            error = e
    if comm.Get_size() > 1:
        result, error = comm.bcast((result, error), root=0)
    if error is not None:
        raise error
    return result


def first_message(comm, message: str | None) -> str | None:
    """Collective: the first message (in rank order) that any rank has, or None."""
    if comm.Get_size() == 1:
        return message
    return next((m for m in comm.allgather(message) if m), None)
