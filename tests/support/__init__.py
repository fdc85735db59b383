"""Test doubles and data makers shared by the test directories (``tests/`` is on ``sys.path`` through its
``conftest.py``): the in-process mock rig (:mod:`support.mock_rig`) and synthetic needle traces
(:mod:`support.synthetic_trace`)."""
