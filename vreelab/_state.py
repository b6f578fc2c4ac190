"""The check of a saved state (``state()`` / ``from_state()`` of every filter, allocator and tracker)."""


def check_state(state, kind: str, keys) -> dict:
    """A state saved by ``kind.state()``: a dict with every key, or ValueError naming the missing one."""
    if not isinstance(state, dict):
        raise ValueError(f"state: expected the dict of {kind}.state(), got {type(state).__name__}")
    for key in keys:
        if key not in state:
            raise ValueError(f"state: {key}: missing (not a {kind} state)")
    return state
