# PID gains tuned by exojax (apso, 150 iterations x 30 particles, seed 0, sides separate) and the controller they were tuned in.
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
#   derivative_filter_tau_s: first-order low-pass on de/dt, alpha = dt / (tau + dt), s;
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
    - velocity
    gains:
      hip_l:
        p: 467.2840576171875
        i: 244.91114807128906
        d: 49.36520004272461
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: back_calculation
        tracking_time_constant: 0.0
        error_deadband: 2.220446049250313e-16
        i_clamp_max: .inf
        i_clamp_min: -.inf
      knee_l:
        p: 116.24484252929688
        i: 503.5929870605469
        d: 10.25931453704834
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: back_calculation
        tracking_time_constant: 0.0
        error_deadband: 2.220446049250313e-16
        i_clamp_max: .inf
        i_clamp_min: -.inf
      ankle_l:
        p: 95.61187744140625
        i: 61.55230712890625
        d: 2.86354923248291
        u_clamp_max: 60.0
        u_clamp_min: -60.0
        antiwindup_strategy: back_calculation
        tracking_time_constant: 0.0
        error_deadband: 2.220446049250313e-16
        i_clamp_max: .inf
        i_clamp_min: -.inf
      hip_r:
        p: 237.30416870117188
        i: 452.12054443359375
        d: 35.10788345336914
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: back_calculation
        tracking_time_constant: 0.0
        error_deadband: 2.220446049250313e-16
        i_clamp_max: .inf
        i_clamp_min: -.inf
      knee_r:
        p: 178.3668975830078
        i: 331.12469482421875
        d: 10.080015182495117
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: back_calculation
        tracking_time_constant: 0.0
        error_deadband: 2.220446049250313e-16
        i_clamp_max: .inf
        i_clamp_min: -.inf
      ankle_r:
        p: 52.16895294189453
        i: 97.45478820800781
        d: 1.8048954010009766
        u_clamp_max: 60.0
        u_clamp_min: -60.0
        antiwindup_strategy: back_calculation
        tracking_time_constant: 0.0
        error_deadband: 2.220446049250313e-16
        i_clamp_max: .inf
        i_clamp_min: -.inf
joint_trajectory_controller:
  ros__parameters:
    gains:
      hip_l:
        p: 467.2840576171875
        i: 244.91114807128906
        d: 49.36520004272461
      knee_l:
        p: 116.24484252929688
        i: 503.5929870605469
        d: 10.25931453704834
      ankle_l:
        p: 95.61187744140625
        i: 61.55230712890625
        d: 2.86354923248291
      hip_r:
        p: 237.30416870117188
        i: 452.12054443359375
        d: 35.10788345336914
      knee_r:
        p: 178.3668975830078
        i: 331.12469482421875
        d: 10.080015182495117
      ankle_r:
        p: 52.16895294189453
        i: 97.45478820800781
        d: 1.8048954010009766
exojax_tuning:
  ros__parameters:
    sides: separate
    law: ros2
    control_period_s: 0.001
    derivative_filter_tau_s: 0.005
    antiwindup: back_calculation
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
      height: 1.62
      mass: 58.0
      period: 2.4
      sides: separate
      model: built-in
