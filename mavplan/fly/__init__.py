"""Fly a plan: ``mavplan fly DIR`` (see :mod:`mavplan.fly.flight` and docs/fly.md)."""
