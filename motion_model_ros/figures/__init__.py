"""
The figures of Probabilistic Robotics chapter 5, drawn from this package's own models.

Every picture is computed by the package itself, so it doubles as a visual test of the core:

* ``velocity_model.png``: Figures 5.3 and 5.4. Top row the density ``p(x_t | u_t, x_{t-1})`` of
  :func:`~motion_model_ros.core.velocity_model.motion_model_velocity` (``jacobian=True``) on an x-y
  grid, the heading marginalised numerically; bottom row samples of
  :func:`~motion_model_ros.core.velocity_model.sample_motion_model_velocity` on the same axes, for
  the noise settings (a) moderate, (b) small angular / large translational error and (c) large
  angular / small translational error.
* ``odometry_model.png``: Figures 5.8 and 5.9, the same for the odometry model (the density
  of Table 5.5 with the variances of the sampler, ``variance_from='control'``).
* ``omni_model.png``: the same for Nav2's omnidirectional model (no book figure): a step
  forward and to the left while turning, the density of ``motion_model_omni``.
* ``noise_distributions.png``: Figure 5.6, the normal and triangular densities with
  histograms of the three noise samplers.
* ``path_belief.png``: Figure 5.10, the belief of a non-sensing robot along a path of straight
  legs and 90-degree turns (the odometry sampler applied repeatedly to one particle set).
* ``bag_cloud.png`` (only with ``--bag``): the cloud of
  :class:`~motion_model_ros.engine.predictor.MotionPredictor` fed with the ``/odom`` poses of a
  rosbag2 recording, at a few update times, over the odometry path; or, for a recording of
  the node (``particlecloud``, no ``/odom``), the clouds it recorded over their means' path.
* ``hero.png``: one strip for the top of the README: velocity density | velocity samples |
  odometry density | odometry samples, setting (a).

The noise of every figure comes from a ROS 2 parameter file in ``config/`` (``figure_*.yaml``)
that the node can load as well, so the picture and the node agree. Command line::

    motion_model_figures OUT_DIR [--only NAME ...] [--samples N] [--grid N] [--bag BAG_DIR]
        [--seed N] [--config-dir DIR]

matplotlib is optional (``pip install motion_model_ros[figures]``): it is imported only when a
figure is drawn. The density grids (:func:`density_grid_xy`) need numpy only.

Where each part lives: :mod:`.scenes` (the motions drawn, the figures' noise files),
:mod:`.grids` (densities on an x-y grid, numpy only), :mod:`.bag` (a bag's odometry through the
prediction engine), :mod:`.render` (matplotlib) and :mod:`.cli` (``motion_model_figures``).
"""

from .bag import (bag_belief, OdometryTrack, read_bag_figure, read_odometry,
                  RecordedClouds)
from .cli import build_parser, main
from .errors import BagError, FiguresError, MissingMatplotlib
from .grids import (cell_centres, density_grid_xy, grid_mass, heading_grid, heading_std,
                    mass_extent)
from .render import model_panels, ModelPanels, render_figures
from .scenes import (ALPHA_COUNTS, compose, default_config_dir, FIGURE_FILES, FigureNoise,
                     FIGURES, load_figure_noise, MODEL_FIGURES, model_control, model_extent,
                     ODOMETRY_MOTION, odometry_control, omni_control, path_belief,
                     path_odometry, sample_model, SETTINGS, snapshot_indices)

__all__ = [
    'ALPHA_COUNTS', 'BagError', 'FIGURES', 'FIGURE_FILES', 'FigureNoise', 'FiguresError',
    'MODEL_FIGURES', 'MissingMatplotlib', 'omni_control',
    'ModelPanels', 'ODOMETRY_MOTION', 'OdometryTrack', 'RecordedClouds', 'SETTINGS',
    'bag_belief', 'build_parser', 'cell_centres', 'compose', 'default_config_dir',
    'density_grid_xy', 'grid_mass', 'heading_grid', 'heading_std', 'load_figure_noise',
    'main', 'mass_extent', 'model_control', 'model_extent', 'model_panels',
    'odometry_control', 'path_belief', 'path_odometry', 'read_bag_figure', 'read_odometry',
    'render_figures', 'sample_model', 'snapshot_indices',
]
