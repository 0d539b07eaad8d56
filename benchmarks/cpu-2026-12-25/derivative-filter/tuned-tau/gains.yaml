# PID gains tuned by exojax (apso, 30 iterations x 30 particles, seed 0, sides shared) and the controller they were tuned in.
# WARNING: pid_controller cannot run the law these gains were tuned with: exojax's derivative is low-pass filtered (tau tuned per group, s: hip 0.00116679, knee 0.00100359, ankle 0.000611113), pid_controller's is not
#
# A ROS 2 parameter file (rcl_yaml_param_parser's format: each top-level key a node, its
# parameters under ros__parameters), for the controller manager to load.
# pid_controller: ros2_controllers' PidController, its keys those of pid_controller/src/
#   pid_controller.yaml in ros2_controllers 6.9.0 (94e74de35f9d04f313aca8f29df66c3a76004aa7):
#   gains.<joint>.p, i, d: Kp (N m/rad), Ki (N m/(rad s)), Kd (N m s/rad) on e = q_ref - q (rad);
#   u_clamp_max/min: the torque limit the gains were simulated with (N m); antiwindup_strategy:
#   conditional_integration; i_clamp_max/min: unbounded (exojax's law has no integral clamp).
#   With law "ros2" (control_toolbox's Pid, the law pid_controller runs: exojax.core.pid.
#   ros2_step) the strategy, tracking_time_constant, error_deadband, u_clamp and i_clamp are
#   the ones simulated.
#   reference_and_state_interfaces: the interfaces simulated: [position] (the derivative of the
#   position error, its difference over the period) or, law "ros2" only, [position, velocity]
#   (the derivative term on the velocity error, reference velocity less the measured velocity).
#   `exojax evaluate --gains` simulates u_clamp as written (at most the model's limit) and
#   refuses an update_rate, antiwindup_strategy or i_clamp it cannot simulate.
# controller_manager: update_rate = 1 / control period (Hz); pid_controller's plugin type.
# joint_trajectory_controller.gains: the same p, i, d (by the robot's joint names) in the form
#   earlier exojax versions wrote; the controller manager loads no such controller from here.
# exojax_tuning (exojax's own keys, which no controller reads):
#   sides: "shared" (left and right of a joint kind tuned as one) or "separate";
#   law: the PID law simulated ("exojax": exojax.core.pid.step, a filtered derivative;
#     "ros2": control_toolbox's Pid as pid_controller runs it, exojax.core.pid.ros2_step);
#   control_period_s: the period the loop was tuned at (the controller's: [loop] control_every
#     physics steps), s;
#   derivative_filter_tau_s: first-order low-pass on de/dt, alpha = dt / (tau + dt), s (where
#     each joint's was tuned, [control] tune_derivative_tau, the search's centre);
#   derivative_filter_tau_per_joint_s: each joint's tuned tau (by role), s, the one simulated
#     (present only where tuned);
#   antiwindup: conditional_integration = the integral holds while the output is saturated and
#     the error drives it further into saturation;
#   torque_limit_nm: the model's actuator limits (by role), N m;
#   joint_names: exojax's role (hip_l ... ankle_r) -> the robot's joint, as pid_controller names
#     it in dof_names and gains;
#   subject: whom the gains were tuned for: height (m) and mass (kg) (absent for a model file,
#     used as written), gait period (s), sides, model ("built-in", or the MJCF's path and its
#     model_sha256); `exojax evaluate` simulates this subject.
controller_manager:
  ros__parameters:
    update_rate: 1000
    pid_controller:
      type: pid_controller/PidController
pid_controller:
  ros__parameters:
    dof_names:
    - hip_l
    - knee_l
    - ankle_l
    - hip_r
    - knee_r
    - ankle_r
    command_interface: effort
    reference_and_state_interfaces:
    - position
    gains:
      hip_l:
        p: 3426.898681640625
        i: 60.36428451538086
        d: 123.3353500366211
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
      knee_l:
        p: 549.6091918945312
        i: 4614.568359375
        d: 25.27367401123047
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
      ankle_l:
        p: 143.07525634765625
        i: 186.04115295410156
        d: 5.055075645446777
        u_clamp_max: 60.0
        u_clamp_min: -60.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
      hip_r:
        p: 3426.898681640625
        i: 60.36428451538086
        d: 123.3353500366211
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
      knee_r:
        p: 549.6091918945312
        i: 4614.568359375
        d: 25.27367401123047
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
      ankle_r:
        p: 143.07525634765625
        i: 186.04115295410156
        d: 5.055075645446777
        u_clamp_max: 60.0
        u_clamp_min: -60.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
joint_trajectory_controller:
  ros__parameters:
    gains:
      hip_l:
        p: 3426.898681640625
        i: 60.36428451538086
        d: 123.3353500366211
      knee_l:
        p: 549.6091918945312
        i: 4614.568359375
        d: 25.27367401123047
      ankle_l:
        p: 143.07525634765625
        i: 186.04115295410156
        d: 5.055075645446777
      hip_r:
        p: 3426.898681640625
        i: 60.36428451538086
        d: 123.3353500366211
      knee_r:
        p: 549.6091918945312
        i: 4614.568359375
        d: 25.27367401123047
      ankle_r:
        p: 143.07525634765625
        i: 186.04115295410156
        d: 5.055075645446777
exojax_tuning:
  ros__parameters:
    sides: shared
    law: exojax
    control_period_s: 0.001
    derivative_filter_tau_s: 0.005
    derivative_filter_tau_per_joint_s:
      hip_l: 0.001166788162663579
      knee_l: 0.0010035873856395483
      ankle_l: 0.0006111130933277309
      hip_r: 0.001166788162663579
      knee_r: 0.0010035873856395483
      ankle_r: 0.0006111130933277309
    antiwindup: conditional_integration
    torque_limit_nm:
      hip_l: 100.0
      knee_l: 100.0
      ankle_l: 60.0
      hip_r: 100.0
      knee_r: 100.0
      ankle_r: 60.0
    joint_names:
      hip_l: hip_l
      knee_l: knee_l
      ankle_l: ankle_l
      hip_r: hip_r
      knee_r: knee_r
      ankle_r: ankle_r
    subject:
      height: 1.755
      mass: 74.2
      period: 2.0
      sides: shared
      model: built-in
