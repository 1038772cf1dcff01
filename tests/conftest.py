"""Test-session set-up shared by every test file."""

from __future__ import annotations

import odd_gym

odd_gym.use_headless_gl()  # before any test creates a MuJoCo GL context
