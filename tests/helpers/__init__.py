"""Helpers the tests share (not test modules): machines, motions, cases, stand-ins, a browser.

- ``machines``: the paper machine (SPEC sec. 6) as the kinematic core's record, its joint
  angles, tilted and random tool axes;
- ``scene_setup``: the paper machine as the scene's arrays, scene geometry from case keys,
  poses given in frame P;
- ``cut_paths``: motions for the cut checks built directly from ball centres;
- ``program_csv``: the per-field reference writer of program.csv;
- ``fuzzing``: case files, a small TOML writer and CLI runs for the reliability suites;
- ``report_cases``, ``report_standins``: small results and synthetic scene/cut for the report;
- ``browser``: headless Chromium over the DevTools protocol.

Fixtures stay in ``tests/conftest.py``.
"""
