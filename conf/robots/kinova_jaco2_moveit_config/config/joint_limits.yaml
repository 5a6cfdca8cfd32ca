# Limits for the time parameterization (what MoveIt's joint_limits.yaml holds): velocities from the URDF, lowered
# on the wrists; accelerations per joint; joint 6 gives none (MoveIt: 1 rad/s², binpick's robot.limits.acceleration).
default_velocity_scaling_factor: 0.5
default_acceleration_scaling_factor: 0.8
joint_limits:
  j2s6s200_joint_1:
    has_velocity_limits: true
    max_velocity: 0.628318530718
    has_acceleration_limits: true
    max_acceleration: 2.0
  j2s6s200_joint_2:
    has_velocity_limits: true
    max_velocity: 0.628318530718
    has_acceleration_limits: true
    max_acceleration: 2.0
  j2s6s200_joint_3:
    has_velocity_limits: true
    max_velocity: 0.628318530718
    has_acceleration_limits: true
    max_acceleration: 2.0
  j2s6s200_joint_4:
    has_velocity_limits: true
    max_velocity: 0.7
    has_acceleration_limits: true
    max_acceleration: 3.0
  j2s6s200_joint_5:
    has_velocity_limits: true
    max_velocity: 0.7
    has_acceleration_limits: true
    max_acceleration: 3.0
  j2s6s200_joint_6:
    has_velocity_limits: true
    max_velocity: 0.7
    has_acceleration_limits: false
    max_acceleration: 0
