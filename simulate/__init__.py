"""Simulated capture sessions: a keyframed sports-motion library, varied athletes, a virtual Vicon with
realistic faults, real C3D files and ground truth for benchmarks.

    from simulate import simulate_session, FaultConfig
    sim = simulate_session("out", "diving", athletes=3, trials=4, seed=0)
    truth = sim.trials[1].load_truth()      # betas, poses, trans, markers_true, missing, swaps, ...
"""
from __future__ import annotations

from simulate.athletes import Athlete
from simulate.faults import FaultConfig, Swap
from simulate.library import SPORTS, SUBMOTIONS
from simulate.motions import Clip, Key, Move, Segment, realize_move
from simulate.session import (SimulatedSession, SimulatedTrial, TrialTruth, load_truth,
                              simulate_session)

__all__ = ["Athlete", "Clip", "FaultConfig", "Key", "Move", "SPORTS", "SUBMOTIONS", "Segment", "SimulatedSession",
           "SimulatedTrial", "Swap", "TrialTruth", "load_truth", "realize_move", "simulate_session"]
