# PID gains tuned by exojax (apso, 150 iterations x 30 particles, seed 0,
# sides shared) and the controller they were tuned in.
#
# pid_controller (ros2_controllers; control_toolbox's PID), parameter names from
#   https://control.ros.org/rolling/doc/ros2_controllers/pid_controller/doc/userdoc.html
#   gains.<joint>.p, i, d: Kp (N m/rad), Ki (N m/(rad s)), Kd (N m s/rad) on e = q_ref - q (rad);
#   u_clamp_max/min: the torque limit (N m); antiwindup_strategy: conditional_integration;
#   i_clamp_max/min: unbounded (exojax's law has no integral clamp).
#   The derivative is of the position error (reference_and_state_interfaces: [position]).
# controller_manager.update_rate: 1 / control period (Hz).
# joint_trajectory_controller.gains: the same p, i, d in the form earlier exojax versions wrote.
# exojax (keys pid_controller has no name for):
#   sides: "shared" (left and right of a joint kind tuned as one) or "separate";
#   control_period_s: the period the loop was tuned at (the controller's: [loop] control_every
#     physics steps), s;
#   derivative_filter_tau_s: first-order low-pass on de/dt, alpha = dt / (tau + dt), s;
#   antiwindup: conditional_integration = the integral holds while the output is saturated and
#     the error drives it further into saturation;
#   torque_limit_nm: the actuators' limits, the clamp applied to the PID's output, N m;
#   joint_names: exojax's role (hip_l ... ankle_r) -> the robot's joint, as pid_controller names
#     it in dof_names and gains (the joint_trajectory_controller block keeps the roles).
controller_manager:
  ros__parameters:
    update_rate: 500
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
        p: 1386.5023193359375
        i: 382.279052734375
        d: 63.79020309448242
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
      knee_l:
        p: 579.1907348632812
        i: 220.90426635742188
        d: 6.195234298706055
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
      ankle_l:
        p: 96.19002532958984
        i: 140.5868682861328
        d: 5.52897834777832
        u_clamp_max: 60.0
        u_clamp_min: -60.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
      hip_r:
        p: 1386.5023193359375
        i: 382.279052734375
        d: 63.79020309448242
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
      knee_r:
        p: 579.1907348632812
        i: 220.90426635742188
        d: 6.195234298706055
        u_clamp_max: 100.0
        u_clamp_min: -100.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
      ankle_r:
        p: 96.19002532958984
        i: 140.5868682861328
        d: 5.52897834777832
        u_clamp_max: 60.0
        u_clamp_min: -60.0
        antiwindup_strategy: conditional_integration
        i_clamp_max: .inf
        i_clamp_min: -.inf
joint_trajectory_controller:
  ros__parameters:
    gains:
      hip_l:
        p: 1386.5023193359375
        i: 382.279052734375
        d: 63.79020309448242
      knee_l:
        p: 579.1907348632812
        i: 220.90426635742188
        d: 6.195234298706055
      ankle_l:
        p: 96.19002532958984
        i: 140.5868682861328
        d: 5.52897834777832
      hip_r:
        p: 1386.5023193359375
        i: 382.279052734375
        d: 63.79020309448242
      knee_r:
        p: 579.1907348632812
        i: 220.90426635742188
        d: 6.195234298706055
      ankle_r:
        p: 96.19002532958984
        i: 140.5868682861328
        d: 5.52897834777832
exojax:
  sides: shared
  control_period_s: 0.002
  derivative_filter_tau_s: 0.005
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
