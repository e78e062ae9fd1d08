"""Offline input design: orthogonal multi-sine maneuvers. Never imports ``sim``."""
