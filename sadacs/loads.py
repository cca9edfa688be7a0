"""Load profiles and command trajectories (SCENARIOS.md: "Load profiles").

All functions are vectorised over ``t`` (s) and shared by the fast solver and the reference,
so both codes see the same loads.

Profiles (``tau = t - start``, ``T = duration``; zero outside ``[start, start + T)`` except
``step``): ``step`` = peak for t >= start; ``pulse`` = peak; ``bang_bang`` = +peak for
tau < T/2, -peak after; ``versine_bang_bang`` = +-peak (1 - cos(4 pi tau / T)) / 2, + in the
first half, - in the second; ``table`` = linear interpolation of (times, values), zero outside.

Spin-up command (``kind = "spin_up"``, the Kane-Ryan-Banerjee 1987 root motion): angle
``(W/T)[tau^2/2 + (T/2 pi)^2 (cos(2 pi tau/T) - 1)]`` for tau < T, then ``W (tau - T/2)``.

Slew command (controllers ``command = {kind = "slew", angle, start, duration}``): a cycloidal
rest-to-rest move, ``theta_c = angle (s - sin(2 pi s) / (2 pi))`` with ``s = clip(tau / T, 0, 1)``:
rate ``angle / T (1 - cos 2 pi s)``, acceleration ``2 pi angle / T^2 sin 2 pi s`` (zero at both
ends, so the commanded torque is continuous).
"""
from __future__ import annotations

import numpy as np


def profile_value(profile, t) -> np.ndarray:
    """Value of a scenario ``Profile`` at times ``t`` (scalar or array)."""
    t = np.asarray(t, dtype=float)
    k = profile.kind
    tau = t - profile.start
    if k == "step":
        return np.where(tau >= 0, profile.peak, 0.0)
    if k == "table":
        v = np.interp(t, profile.times, profile.values)
        return np.where((t >= profile.times[0]) & (t <= profile.times[-1]), v, 0.0)
    T = profile.duration
    inside = (tau >= 0) & (tau < T)
    if k == "pulse":
        return np.where(inside, profile.peak, 0.0)
    if k == "bang_bang":
        return np.where(inside, np.where(tau < 0.5 * T, profile.peak, -profile.peak), 0.0)
    if k == "versine_bang_bang":
        v = 0.5 * profile.peak * (1.0 - np.cos(4.0 * np.pi * tau / T))
        return np.where(inside, np.where(tau < 0.5 * T, v, -v), 0.0)
    raise ValueError(f"unknown profile kind {k!r}")


def profile_breakpoints(profile) -> list[float]:
    """Times where the profile (or its slope) is discontinuous."""
    if profile.kind == "step":
        return [profile.start]
    if profile.kind == "table":
        return list(profile.times)
    T = profile.duration
    if profile.kind == "versine_bang_bang":
        return [profile.start, profile.start + T]
    return [profile.start, profile.start + 0.5 * T, profile.start + T]


def command_value(command, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(angle rad, rate rad/s, acceleration rad/s^2) of a command at times t.

    ``hold``: angle constant (the command's ``angle``), zero rate and acceleration.
    """
    t = np.asarray(t, dtype=float)
    if command.kind == "hold":
        z = np.zeros_like(t)
        return z + command.angle, z, z
    if command.kind == "spin_up":
        W, T = command.rate, command.duration
        tau = np.maximum(t - command.start, 0.0)
        c = T / (2 * np.pi)
        inside = tau < T
        ang = np.where(inside, W / T * (0.5 * tau ** 2 + c * c * (np.cos(tau / c) - 1.0)), W * (tau - 0.5 * T))
        rate = np.where(inside, W / T * (tau - c * np.sin(tau / c)), W)
        acc = np.where(inside, W / T * (1.0 - np.cos(tau / c)), 0.0)
        return ang, rate, acc
    T = command.duration
    s = np.clip((t - command.start) / T, 0.0, 1.0)
    inside = (t >= command.start) & (t < command.start + T)
    a = command.angle
    ang = a * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    rate = np.where(inside, a / T * (1 - np.cos(2 * np.pi * s)), 0.0)
    acc = np.where(inside, 2 * np.pi * a / T ** 2 * np.sin(2 * np.pi * s), 0.0)
    return ang, rate, acc


def command_breakpoints(command) -> list[float]:
    if command.kind == "hold":
        return []
    return [command.start, command.start + command.duration]
