"""The lab store: raw C3D bytes by sha256, a SQLite catalog, parsed trial arrays and fits in HDF5."""
from mocap_ingest.store.arrays import TRIAL_ENCODING, TRIAL_VERSION, read_trial_h5, write_trial_h5
from mocap_ingest.store.records import FitRecord, IngestResult, SessionRecord, TrialRecord, VerifyReport
from mocap_ingest.store.store import READER_VERSION, STORE_FORMAT, STORE_VERSION, Store, config_hash

__all__ = ["FitRecord", "IngestResult", "READER_VERSION", "STORE_FORMAT", "STORE_VERSION", "SessionRecord", "Store",
           "TRIAL_ENCODING", "TRIAL_VERSION", "TrialRecord", "VerifyReport", "config_hash", "read_trial_h5",
           "write_trial_h5"]
