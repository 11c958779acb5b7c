"""A resumable, crash-safe HDF5 store for an emcee chain.

Sampling runs on emcee's in-memory :class:`emcee.backends.Backend`; every
``save`` writes the whole chain (positions, log-probabilities, acceptance
counts, the random state and the run's fingerprint) to a temporary file and
renames it onto the target, so the file on disk is always a complete chain:
a run killed at any moment resumes from the last save and loses only the
steps after it, and never finds a half-written file.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import emcee
import h5py


class ChainMismatch(ValueError):
    """A stored chain that belongs to another run (other data, priors or settings)."""


class ResumableBackend(emcee.backends.Backend):
    """emcee's in-memory backend, with atomic saves to and loads from HDF5."""

    #: Arrays the run needs to resume exactly (e.g. a proposal's covariance).
    extras: dict

    def save(self, path, fingerprint: dict) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        try:
            with h5py.File(tmp, "w") as f:
                f.attrs["fingerprint"] = json.dumps(fingerprint, sort_keys=True)
                f.attrs["iteration"] = self.iteration
                f.create_dataset("chain", data=self.chain[: self.iteration])
                f.create_dataset("log_prob", data=self.log_prob[: self.iteration])
                f.create_dataset("accepted", data=self.accepted)
                name, keys, pos, has_gauss, cached = self.random_state
                f.attrs["rng_name"] = name
                f.create_dataset("rng_keys", data=keys)
                f.attrs["rng_pos"], f.attrs["rng_has_gauss"], f.attrs["rng_cached"] = pos, has_gauss, cached
                for key, value in getattr(self, "extras", {}).items():
                    f.create_dataset(f"extra/{key}", data=value)
                f.flush()
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(tmp, 0o666 & ~mask)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path, fingerprint: dict) -> ResumableBackend:
        """The chain stored at ``path``; :class:`ChainMismatch` if it was made
        for another run, ``ValueError`` if the file is not a chain store."""
        try:
            with h5py.File(path, "r") as f:
                stored = json.loads(f.attrs["fingerprint"])
                if stored != json.loads(json.dumps(fingerprint, sort_keys=True)):
                    changed = sorted(k for k in set(stored) | set(fingerprint) if stored.get(k) != fingerprint.get(k))
                    raise ChainMismatch(f"{path} holds a chain of another run (differs in {', '.join(changed)}); "
                                        "remove it or write to another --out")
                chain, log_prob, accepted = f["chain"][()], f["log_prob"][()], f["accepted"][()]
                state = (str(f.attrs["rng_name"]), f["rng_keys"][()], int(f.attrs["rng_pos"]),
                         int(f.attrs["rng_has_gauss"]), float(f.attrs["rng_cached"]))
                extras = {key: f["extra"][key][()] for key in f.get("extra", {})}
        except (OSError, KeyError) as exc:
            raise ValueError(f"{path}: not a readable silo-uq chain file ({exc})") from None
        backend = cls()
        backend.reset(chain.shape[1], chain.shape[2])
        backend.chain, backend.log_prob, backend.accepted = chain, log_prob, accepted
        backend.iteration = chain.shape[0]
        backend.random_state = state
        backend.extras = extras
        return backend
