"""MoSh-like fitter: SMPL shape, latent marker placement and per-frame pose from labeled markers.

Stage 1 (`calibrate`) fits a subject once; stage 2 (`track`) fits every frame with a batched
Levenberg-Marquardt on the analytic LBS Jacobian (`body.kinematics`, `solver`); `pipeline` ties both to trials and
the lab store; `fit_io` reads and writes `sportscap.fit` HDF5 files; `export` writes AMASS .npz and C3D.
"""
from fit.calibrate import SubjectCalibration, calibrate_subject
from fit.config import FitConfig
from fit.fit_io import FIT_ENCODING, FIT_VERSION, FitFormatError, read_fit, write_fit
from fit.pipeline import FITTER_VERSION, FitOutcome, fit_store, fit_trial, fit_trials
from fit.prior import PosePrior, default_pose_prior, fit_pose_prior
from fit.result import Fit, quality_summary

__all__ = ["FIT_ENCODING", "FIT_VERSION", "FITTER_VERSION", "Fit", "FitConfig", "FitFormatError", "FitOutcome",
           "PosePrior", "SubjectCalibration", "calibrate_subject", "default_pose_prior",
           "fit_pose_prior", "fit_store", "fit_trial", "fit_trials", "quality_summary", "read_fit", "write_fit"]
