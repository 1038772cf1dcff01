# Default ODD robot: documented estimates (the paper gives no dimensions).
# Every field, its unit and its source: docs/parameters.md. SI units; angles in degrees here.
wheel_radius: 0.0763          # m, RoboMaster-class 152.5 mm Mecanum wheel
wheel_width: 0.045            # m
wheel_spacing: 0.095          # m, w: W1-W2 (and W3-W4) centre distance
roller_angles_deg: [45, -45, 45, -45]   # wheels 1..4, roller axis to B_x, mirror-symmetric pattern
d_min: 0.20                   # m
d_max: 0.50                   # m
d_init: 0.32                  # m
wheel_mass: 0.55              # kg per wheel (rotating)
wheel_inertia: 1.6e-3         # kg m^2 per wheel about its axle
group_mass: 2.2               # kg per group, non-rotating
group_com_height: 0.06        # m above the wheel axis
platform_mass: 0.8            # kg, self-centering platform
payload_mass: 3.5             # kg
payload_com_height: 0.32      # m above the wheel axis
payload_inertia: [0.045, 0.040, 0.030]   # kg m^2 about its own CoM (B_x, B_y, B_z)
suspension_stiffness: 4000.0  # N/m per wheel
suspension_damping: 120.0     # N s/m per wheel
suspension_travel: 0.015      # m each way
slide_friction: 3.0           # N Coulomb, per slide
slide_damping: 2.0            # N s/m, per slide
slide_stiction: 0.0           # N breakaway above Coulomb, per slide (0: none)
slide_stribeck_velocity: 0.005  # m/s, breakaway -> Coulomb (used with stiction)
slide_asymmetry: 0.0          # -, left x (1 + a), right x (1 - a)
centering_backlash: 0.0       # m, free play in q_left - q_right (0: none)
centering_stiffness: 0.0      # N/m, rack and pinion (0: rigid joint equality)
wheel_radius_offsets: [0.0, 0.0, 0.0, 0.0]   # m, per wheel, added to wheel_radius
ground_friction: 0.9          # -, rubber rollers on a hard floor
roller_friction: 0.015        # -, along a roller's free direction
gear_ratio: 19.203208556      # 3591/187 to 11 digits, M3508 P19 (RobotParams() has the same value)
torque_constant: 0.3          # N m/A at the output (M3508 datasheet)
rotor_inertia: 1.8e-5         # kg m^2 at the rotor (estimate)
max_current: 20.0             # A, C620 command range
speed_constant: 24.48         # rpm/V at the output (M3508 datasheet)
phase_resistance: 0.194       # Ohm
supply_voltage: 24.0          # V
current_loop_tau: 0.6e-3      # s, C620 closed current loop (estimate)
motor_coulomb_friction: 0.13  # N m at the output, fits the 0.78 A no-load current (docs/hardware.md)
motor_viscous_friction: 2.0e-3  # N m s/rad at the output
noslip_iterations: 0          # MuJoCo noslip post-pass (0: the solver's soft contacts, with creep)
