"""The bottom layer every other package may import: error types, clip validation, atomic output.

- :mod:`emdfx_base.errors`: :class:`InputError` and :class:`ParameterError` (the CLI turns them
  into exit code 2 with the message alone);
- :mod:`emdfx_base.clip`: what an input clip is (:func:`check_clip`);
- :mod:`emdfx_base.atomic`: outputs that appear complete or not at all;
- :mod:`emdfx_base.truth`: truth track CSV files (`frame,row,col`).

It imports nothing of the project (``tests/test_architecture.py`` checks it).
"""
