"""A particle set: ``N`` poses ``(x, y, theta)`` in one ``(N, 3)`` float64 array (ROS-free)."""

import math
from typing import Optional, Sequence

import numpy as np

from .angles import wrap_angle

#: An upper bound so no request (a parameter, a service call) can exhaust memory: 10^7
#: particles are 240 MB of poses plus the sampler's temporaries.
MAX_PARTICLES = 10_000_000


def pose_covariance_factor(covariance) -> np.ndarray:
    """
    Return ``L`` with ``L @ L.T == covariance`` for a symmetric PSD 3x3 covariance.

    Eigen-decomposition rather than Cholesky so that singular covariances (a cloud that is
    certain in some direction, e.g. all zeros) are legal. Rejects non-finite, asymmetric or
    non-positive-semidefinite input with ``ValueError``.
    """
    covariance = np.asarray(covariance, dtype=np.float64)
    if covariance.shape != (3, 3):
        raise ValueError(f'pose covariance must be 3x3, got shape {covariance.shape}')
    if not np.all(np.isfinite(covariance)):
        raise ValueError('pose covariance must be finite')
    scale = max(1.0, float(np.max(np.abs(covariance))))
    if not np.allclose(covariance, covariance.T, rtol=0.0, atol=1e-9 * scale):
        raise ValueError('pose covariance must be symmetric')
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)
    if eigenvalues[0] < -1e-9 * scale:
        raise ValueError('pose covariance must be positive semi-definite '
                         f'(smallest eigenvalue {eigenvalues[0]:.3g})')
    return eigenvectors * np.sqrt(np.clip(eigenvalues, 0.0, None))


class ParticleSet:
    """
    ``N`` pose hypotheses, updated in place by the samplers of the motion models.

    ``poses`` is a C-contiguous ``(N, 3)`` float64 array of ``(x, y, theta)`` in metres and
    radians, theta in ``[-pi, pi)``. All particles have equal weight (this package does the
    prediction step only: no sensor update, no resampling).
    """

    def __init__(self, poses) -> None:
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f'poses must have shape (N, 3), got {poses.shape}')
        if poses.shape[0] < 1 or poses.shape[0] > MAX_PARTICLES:
            raise ValueError(f'number of particles must be in [1, {MAX_PARTICLES}], '
                             f'got {poses.shape[0]}')
        if not np.all(np.isfinite(poses)):
            raise ValueError('poses must be finite')
        wrap_angle(poses[:, 2], out=poses[:, 2])
        self.poses = poses

    @classmethod
    def from_gaussian(cls, mean: Sequence[float], covariance, count: int,
                      rng: np.random.Generator) -> 'ParticleSet':
        """
        Draw ``count`` particles from a Gaussian around ``mean = (x, y, theta)``.

        :param covariance: 3x3 covariance of ``(x, y, theta)`` (m^2, m^2, rad^2, PSD); the
            theta column may be wider than ``pi``: angles are wrapped after drawing.
        """
        mean = np.asarray(mean, dtype=np.float64)
        if mean.shape != (3,) or not np.all(np.isfinite(mean)):
            raise ValueError(f'mean must be 3 finite numbers (x, y, theta), got {mean!r}')
        count = int(count)
        if count < 1 or count > MAX_PARTICLES:
            raise ValueError(f'number of particles must be in [1, {MAX_PARTICLES}], '
                             f'got {count}')
        factor = pose_covariance_factor(covariance)
        poses = rng.standard_normal((count, 3)) @ factor.T
        poses += mean
        return cls(poses)

    def __len__(self) -> int:
        """Return the number of particles."""
        return self.poses.shape[0]

    def mean(self) -> np.ndarray:
        """
        Return the mean pose ``(x, y, theta)``; theta is the circular mean.

        If the headings cancel out exactly (no preferred direction) theta is 0.
        """
        sin_mean = float(np.mean(np.sin(self.poses[:, 2])))
        cos_mean = float(np.mean(np.cos(self.poses[:, 2])))
        theta = math.atan2(sin_mean, cos_mean) if (sin_mean or cos_mean) else 0.0
        return np.array([np.mean(self.poses[:, 0]), np.mean(self.poses[:, 1]), theta])

    def covariance(self, mean: Optional[np.ndarray] = None) -> np.ndarray:
        """
        Return the 3x3 covariance of ``(x, y, theta)`` about :meth:`mean`.

        Heading deviations are wrapped about the circular mean, so a cloud straddling
        ``+-pi`` has a small angular variance, as it should. Population covariance (divides by
        ``N``), units m^2, m rad, rad^2.
        """
        if mean is None:
            mean = self.mean()
        deviations = self.poses - mean
        wrap_angle(deviations[:, 2], out=deviations[:, 2])
        return deviations.T @ deviations / len(self)
