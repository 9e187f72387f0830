"""The main job end to end: simulate a session, ingest it, fit it, build and publish a prior, write reports."""
from pipeline.demo import DemoResult, run_demo

__all__ = ["DemoResult", "run_demo"]
