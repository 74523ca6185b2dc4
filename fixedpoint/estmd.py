"""Placeholder until the integer estmd lands (being written now)."""


def estmd(frames_u8, config=None):
    raise NotImplementedError
