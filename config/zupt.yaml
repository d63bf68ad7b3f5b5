"/**":
  ros__parameters:
    imu:
      # gyro angle random walk [deg/sqrt(h)]
      gyro_arw_deg_rt_h: 2.0
      # accelerometer velocity random walk [mg/sqrt(Hz)]
      accel_vrw_mg_rt_hz: 1.0
      # gyro bias random walk (15-state filter only) [deg/h/sqrt(h)]
      gyro_bias_rw_deg_h_rt_h: 10.0
      # accelerometer bias random walk (15-state filter only) [micro-g/sqrt(h)]
      accel_bias_rw_ug_rt_h: 1000.0
      # initial gyro bias uncertainty (15-state filter only) [deg/h]
      gyro_bias_sigma_deg_h: 100.0
      # initial accelerometer bias uncertainty (15-state filter only) [micro-g]
      accel_bias_sigma_ug: 5000.0
      # gyro full scale per axis (2000 deg/s): a sample at or beyond it is used, flagged clipped on that axis [rad/s]
      gyro_range_rad_s: 34.9
      # accelerometer full scale per axis (16 g): a sample at or beyond it is used, flagged clipped [m/s^2]
      accel_range_m_s2: 156.9
      # auto-detected gyro saturation: only flat tops above this rate count [deg/s]
      gyro_clip_min_deg_s: 200.0
      # auto-detected gyro saturation: largest spread of a flat top, as a fraction of the rate
      gyro_clip_tolerance: 0.005
      # auto-detected gyro saturation: shortest flat top; one makes its level the axis's ceiling, and samples at it are clipped [ms]
      gyro_clip_flat_ms: 20.0
      # auto-detected gyro saturation: band below a learnt ceiling within which a sample of that axis and sign is clipped, as a fraction of the ceiling
      gyro_clip_band: 0.005
      # auto-detected gyro saturation: band below the lowest learnt ceiling within which a sample on any axis is clipped (one full scale per device; 0 = off)
      gyro_clip_shared_band: 0.0
      # gyro magnitude per axis beyond which a sample is physically impossible and rejected (beyond_hard_limit) [rad/s]
      gyro_hard_limit_rad_s: 69.8
      # accelerometer magnitude per axis beyond which a sample is physically impossible and rejected [m/s^2]
      accel_hard_limit_m_s2: 490.3
    detector:
      # stance detector: footfall (threshold following each footfall's quietest level, any gait), shoe, are, mv, mag, adaptive
      type: "footfall"
      # trailing detector window [s]
      window_s: 0.02
      # threshold on the detector statistic; 0 = the type's default (shoe 3e4, are 3e4, mv 1e2, mag 3e3; adaptive: its fallback; footfall: its absolute floor, 3e4)
      threshold: 0.0
      # detector accelerometer noise scale [m/s^2]
      accel_sigma_m_s2: 0.01
      # detector gyro noise scale [deg/s]
      gyro_sigma_deg_s: 0.1
      # minimum stance before ZUPTs start [s]
      min_stance_s: 0.0
      # minimum swing before a new stance may start [s]
      min_swing_s: 0.1
      # a swing this short inside a stance is a flicker: stance may resume at once [s]
      max_flicker_s: 0.02
      # adaptive threshold: statistic history [s]
      adaptive_horizon_s: 3.0
      # adaptive threshold: update period [s]
      adaptive_update_s: 0.1
      # adaptive threshold position between the low and high quantiles of log statistic
      adaptive_fraction: 0.3
      # footfall: stance within this factor of the lowest statistic of the last 1.5 strides (K)
      footfall_floor_ratio: 4.0
      # footfall: the threshold stays below this fraction of the swing's peak angular-rate term (rho)
      footfall_swing_ratio: 0.1
      # footfall: while no footfall floor is known (stream start, after a stand) stance is below this fraction of the swing's peak angular-rate term (c)
      footfall_learning_contrast: 0.0
    zupt:
      # ZUPT velocity measurement noise w (paper: 0.001-0.1) [m/s]
      sigma_mps: 0.05
      # correlation time of the foot's residual stance velocity: one ZUPT per this interval of a stance (decimated, variance sigma_mps^2), so a stance's information does not grow with the sample rate; 0 = a ZUPT at every sample (the paper) [s]
      correlation_s: 0.02
      # sigma per axis of the foot's residual velocity common to a whole stance (slow roll, slip): no ZUPT of that stance can remove it, so each stride of length T (stance start to stance start, at most 2 s) adds (this * T)^2 to the position variance (15-state filter only; 9 states are the paper's model); 0 = off [m/s]
      stance_velocity_sigma_mps: 0.03
      # sigma of the IMU's height above the point the foot rolls about in stance (heel, then the ball of the foot; an instep- or heel-mounted IMU sits 0.05-0.1 m above the sole): a rolling foot moves the IMU at omega x h up_b while every ZUPT pins it, so each stride is off by about h w T (w = the stance's mean omega x up_b, T the stride), the same h for the whole walk: a consider term h^2 u u^T, u = sum_k w_k T_k, of the horizontal position covariance (15-state filter only; 0 = off) [m]
      roll_lever_sigma_m: 0.1
      # ZUPT NIS beyond which an innovation is impossible under the model (chi-square, 3 dof; 16.27 = p 0.001): the update is still made in full; the unexplained velocity adds position variance over the swing and a heading kick carried in the position covariance only (15-state filter only; 0 = off)
      innovation_gate: 16.27
      # a stance sample whose body vertical (filter attitude) is more than this from the one at the last ZUPT gets no ZUPT (a quiet instant in the swing, not a footfall), unless its stance has lasted longer than the one that set that reference; 0 = off [deg]
      max_tilt_change_deg: 45.0
      # the last ZUPT's body vertical is the reference of max_tilt_change_deg for this long; after it the next stance is taken whatever its tilt [s]
      tilt_reference_max_s: 1.0
      # also apply a zero-angular-rate update during stance (needs filter.states = 15)
      zaru: false
      # ZARU angular rate noise (foot micro-motion included) [deg/s]
      zaru_sigma_deg_s: 1.0
    filter:
      # error states: 9 (attitude, velocity, position, as in the paper) or 15 (+ gyro and accelerometer biases) (read-only)
      states: 15
      # error formulation of the 15-state filter: invariant (right-invariant EKF on SE_2(3), heading stays unobservable) or standard; the 9-state filter is always the paper's standard EKF
      formulation: "invariant"
      # gravity magnitude; 0 = estimate from the initial rest [m/s^2]
      gravity_m_s2: 0.0
      # how far above a clipped gyro reading the true rate may be: caps a reconstructed peak, and bounds the rotation noise of a clip too long to reconstruct [deg/s]
      clip_excess_rate_deg_s: 500.0
      # longest gyro clip whose peak is reconstructed: its samples are held until it ends (their outputs come that much later); 0 = navigate clipped samples as read [ms]
      clip_repair_max_ms: 200.0
      # a swing's rebuilt gyro clips are held until its footfall, at most this long, and their excess rotation fitted so the foot is still at the footfall (the stance's first detector.window_s); their outputs come that much later; 0 = off [ms]
      clip_touchdown_max_ms: 800.0
      # sigma per axis of a touchdown's velocity error from all but the gyro clips: sizes the uncertainty of each fitted clip excess (heading kick and position error booked from it, consider terms) [m/s]
      clip_fit_velocity_sigma_mps: 0.15
      # error (1 sigma) of a reconstructed peak's rate, averaged over the clip: a clip of duration T adds rotation noise (this x T)^2 about the clipped axis, once [deg/s]
      clip_fit_rate_sigma_deg_s: 45.0
      # gyro scale-factor and misalignment error: each step's heading change dpsi adds heading noise of sigma this * |dpsi| at the next stance, and, as one error for the whole walk, the net turn's rotation of the track (position covariance only)
      gyro_scale_sigma: 0.01
    alignment:
      # initial heading of the sensor x axis: ENU yaw (REP-103), counter-clockwise from odom +x (east); 90 = north, +y of odom [deg]
      initial_yaw_deg: 90.0
      # initial heading uncertainty (paper: 0) [deg]
      initial_heading_sigma_deg: 0.0
      # initial rest used for alignment (at most) [s]
      rest_s: 1.0
      # shortest rest accepted for alignment (a recording that starts in motion aligns at its first stance this long) [s]
      min_rest_s: 0.03
      # a rest whose |mean specific force| is below this is refused for alignment (counted) [m/s^2]
      gravity_min_m_s2: 9.0
      # a rest whose |mean specific force| is above this is refused for alignment (counted) [m/s^2]
      gravity_max_m_s2: 10.6
      # lower bound of the initial roll/pitch sigma [deg]
      tilt_sigma_floor_deg: 0.0
      # take the mean gyro at the initial rest as its bias
      estimate_gyro_bias: false
    input:
      # longest accepted gap between samples; longer gaps pause navigation until the next rest (re-alignment, position kept) [s]
      max_gap_s: 0.1
      # expected IMU rate (0 = not checked) [Hz]
      nominal_rate_hz: 0.0
      # re-initialise when the stamps jump back and stay back (10 samples; else keep rejecting them); a jump forward is a gap
      reset_on_time_jump: true
      # largest speed of the foot during a gap longer than max_gap_s: at the re-alignment each position axis gets variance (this x gap)^2 / 4 (a displacement uniform in the disc of that radius) [m/s]
      gap_velocity_bound_mps: 3.0
      # reliable IMU subscription (lossless replay from a reliable publisher; a best-effort driver is then not heard); default best effort (read-only)
      reliable: false
    node:
      # world frame of the published pose (ENU, REP-105) (read-only)
      world_frame: "odom"
      # pose/odometry publication rate [Hz]
      publish_rate_hz: 50.0
      # also publish at each stance onset
      publish_on_stance: false
      # poses kept in ~/path
      path_length: 2000
      # diagnostics period [s]
      diagnostics_period_s: 1.0
      # the IMU stream is stale (diagnostics ERROR) after this wall time without a message [s]
      stale_timeout_s: 0.5
      # broadcast odom -> the child frame on /tf (where tf2_msgs is importable)
      publish_tf: true
      # between publication ticks take the IMU messages together shortly before the next tick's (fewer wake-ups; ~/stance and ~/path up to one publication period later)
      hold_between_ticks: true
    frames:
      # child frame of ~/odom and of the TF: empty = the IMU messages' header frame_id (imu_link when that is empty too) (read-only)
      body: ""
