# motion_model_node: every parameter with its default.
#   ros2 run motion_model_ros motion_model_node --ros-args --params-file motion_model.yaml
# '/**' applies to the node under any name and namespace. Units: m, rad, s, Hz.
# Floats may be written as integers (1 for 1.0). "read-only" = fixed at start.
/**:
  ros__parameters:
    # Motion model: odometry (Table 5.6, from nav_msgs/Odometry poses), velocity
    # (Table 5.3, from velocity commands or the odometry twist), omni (Nav2's
    # OmniMotionModel for holonomic bases, from odometry poses) or stationary (Beluga's:
    # the cloud does not move but diffuses with time). Switchable at run time.
    model: odometry

    odometry:
      # Noise of the odometry model, each in [0, 10]:
      alpha1: 0.2  # rad^2/rad^2: rotation noise from rotation
      alpha2: 0.2  # rad^2/m^2: rotation noise from translation
      alpha3: 0.2  # m^2/m^2: translation noise from translation
      alpha4: 0.2  # m^2/rad^2: translation noise from rotation
      # m, [0, 1]: a smaller translation counts as rotation in place (delta_rot1 = 0).
      min_translation: 0.01
      # Take rotation noise from min(|rot|, pi - |rot|): reversing is as noisy as
      # driving forwards (as AMCL does). false = the book's formula.
      fold_reverse: true
      # Robot-side corrections (motion_model_calibrate writes them), in [0.1, 10]: the
      # odometry increment's translation and rotation are multiplied by these before the
      # model. 1 = none.
      translation_scale: 1.0
      rotation_scale: 1.0
      # m, [-1, 1]: the heading error turns about the point this far ahead on the robot's
      # x axis, so that turning in place spreads sideways too. 0 = the book's form.
      rotation_center_offset: 0.0

    velocity:
      # Noise of the velocity model, each in [0, 10]; v in m/s, omega in rad/s:
      alpha1: 0.1   # variance of v from v^2
      alpha2: 0.05  # variance of v from omega^2
      alpha3: 0.05  # variance of omega from v^2
      alpha4: 0.1   # variance of omega from omega^2
      alpha5: 0.02  # variance of the final rotation rate gamma from v^2
      alpha6: 0.02  # variance of gamma from omega^2
      # Input of the velocity model: cmd_vel (commanded) or odom (measured twist of the
      # odometry message).
      source: cmd_vel
      # Robot-side corrections (motion_model_calibrate writes them): the input (v, omega)
      # becomes (v_scale v + v_offset, omega_scale omega + omega_offset) before the model;
      # a full stop stays a stop. Scales in [0.1, 10], offsets in [-10, 10] m/s, rad/s.
      v_scale: 1.0
      v_offset: 0.0
      omega_scale: 1.0
      omega_offset: 0.0
      # Speed the robot loses while it turns (m/s per rad/s of commanded omega, in [-1, 1]):
      # turn_slowdown |omega| is taken off |v_scale v + v_offset|, never below 0.
      turn_slowdown: 0.0
      # Noise after a stop (motion_model_calibrate fits it): a robot settles after its
      # command stops, so the cloud diffuses at these rates (m^2/s along and across the
      # heading, rad^2/s) times exp(-t / decay), t the time since the stop (s), for 14
      # decay times. 0 = the book's model: at rest the cloud does not move.
      stop_diffusion_position: 0.0
      stop_diffusion_theta: 0.0
      stop_diffusion_decay: 0.5

    omni:
      # Noise of the omni model (Nav2's alpha1..alpha5), each in [0, 1000]; t is the
      # step's length (m), r its rotation (rad):
      alpha1: 0.2  # rad^2/rad^2: rotation noise from rotation
      alpha2: 0.2  # rad^2/m^2: rotation noise from translation
      alpha3: 0.2  # m^2/m^2: noise along the step from translation
      alpha4: 0.2  # m^2/rad^2: noise along the step, and (Nav2) across it, from rotation
      alpha5: 0.2  # m^2/m^2: noise across the step (strafe) from translation
      # true: the strafe noise from rotation is alpha6 (m^2/rad^2), not alpha4 as in Nav2.
      separate_strafe_alpha: false
      alpha6: 0.2
      # m, [0, 1], with separate_strafe_alpha only: a shorter step takes its noise axes
      # from the particle's heading instead of the step's (meaningless) bearing.
      min_translation: 0.01

    stationary:
      # Random walk of the stationary model: variance added per second along and across
      # each particle's heading (m^2/s) and of the heading (rad^2/s), each in [0, 100];
      # the standard deviation after T s is sqrt(value T).
      diffusion_x: 0.0001
      diffusion_y: 0.0001
      diffusion_theta: 0.0001

    noise:
      # Error distribution of every model: normal or triangular (Table 5.4), or student_t
      # (heavy-tailed, of the variance the alphas give, student_t_dof degrees of freedom).
      distribution: normal
      # Sampler of the normal distribution: exact (numpy Gaussian) or book_12 (the
      # book's sum of 12 uniforms). Ignored for triangular.
      normal_sampler: exact
      # Degrees of freedom of the student_t distribution ([2.1, 1000]; smaller is
      # heavier-tailed). Ignored for normal and triangular.
      student_t_dof: 5.0

    # Odometry and omni model gates: update once the robot moved more than update_min_d (m,
    # [0, 100]; 0 = on every motion) or turned more than update_min_a (rad, [0, 2 pi];
    # >= pi = never by rotation alone) since the last update.
    update_min_d: 0.25
    update_min_a: 0.2

    # Velocity and stationary models: updates on the time grid k / update_rate (Hz,
    # [0.01, 1000]); a timer at this rate advances the grid when no message arrives.
    update_rate: 10.0
    # Velocity model: a command older than this (s, [0, 60]) counts as a stop.
    cmd_vel_timeout: 0.5
    # read-only. true: cmd_vel is geometry_msgs/TwistStamped (uses its header stamp);
    # false: geometry_msgs/Twist, stamped on receipt with the node clock.
    cmd_vel_stamped: false

    # Number of particles, [1, 10000000]; a change resamples the current cloud.
    num_particles: 2000

    # Initial cloud: Gaussian around initial_pose (m, m, rad, in global_frame_id) with
    # variances initial_cov.xx, yy (m^2, [0, 10000]) and aa (rad^2, [0, 100]).
    initial_pose:
      x: 0.0
      y: 0.0
      yaw: 0.0
    initial_cov:
      xx: 0.25
      yy: 0.25
      aa: 0.0685
    # Centre the initial cloud (and ~/reset) on the latest odometry pose instead of
    # initial_pose; until the first one the cloud waits (no velocity command moves it,
    # nothing is published).
    initial_pose_from_odom: true

    # read-only. Seed of the random generator; negative = fresh entropy on every start.
    random_seed: -1

    # read-only. Frame of the published cloud; initialpose messages in another
    # (non-empty) frame are ignored.
    global_frame_id: odom

    # Upper bound on the poses in one particlecloud message, thinned evenly
    # ([0, 10000000], 0 = all). pose_estimate always uses every particle.
    max_published_poses: 0
    # Upper bound on the publishing rate (Hz, [0, 1000], 0 = every update). An update
    # inside the window is published when the window ends, never dropped.
    max_publish_rate: 0.0

    # Messages queued together on odom or cmd_vel (the node fell behind, [0, 1000]) at which
    # they are one update and one cloud, all of their motion kept: 2 = any backlog (the
    # latency stays bounded); 0 = never, one update per message (offline's clouds byte for
    # byte). Ignored offline.
    coalesce_backlog: 2

    # Evaluate sin/cos of the cloud encoder and of the samplers in float32 (SIMD): about 5 %
    # faster cloud encoding, samplers unchanged (benchmarks/results.md); a position step
    # changes by less than 1e-6 of its length, a quaternion component by less than 1.2e-7.
    fast_trig: false

    odom_jump:
      # A larger step in one odometry message is an odometry reset: re-anchor, do not
      # move the particles. max_distance in m ([0.001, 1e6]), max_angle in rad
      # ([0.001, 2 pi]; >= pi disables the angle check).
      max_distance: 1.0
      max_angle: 1.5707963267948966
