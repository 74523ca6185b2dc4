"""Placeholder until the integer pixel_emd lands (being written now)."""


def pixel_emd(frames_u8, config=None):
    raise NotImplementedError
