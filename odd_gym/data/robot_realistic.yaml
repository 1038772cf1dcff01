# "Realistic" ODD robot: the default robot (robot_default.yaml) with the imperfections of a built one, each a
# plausible value within the ranges of docs/parameters.md ("Imperfections", with their sources), fixed before any
# comparison was run. Only these keys differ from the default. SI units; angles in degrees.
base: default
roller_angles_deg: [45.5, -44.6, 44.8, -45.4]   # +-0.4..0.6 deg: rollers in stamped or printed hub plates
slide_stiction: 1.0            # N above Coulomb: breakaway 4 N = 1.33 x (sealed carriages; paper: "greater static friction")
slide_stribeck_velocity: 0.005 # m/s, breakaway -> Coulomb (lubricated contacts: 0.1-10 mm/s)
slide_asymmetry: 0.2           # left slide 3.6 N, right 2.4 N Coulomb (seal drag 2-5 N per carriage)
centering_backlash: 0.0005     # m in q_left - q_right: two module-1 meshes plus the racks' mounting tolerance
centering_stiffness: 0.0       # rigid beyond the play (a real one, ~5e4-1e5 N/m, is stiffer than the solver's constraint)
wheel_radius_offsets: [0.00025, -0.00015, 0.0001, -0.0002]   # m: +-0.3 % roller tolerance and wear
noslip_iterations: 2           # the solver's contact creep removed (docs/model.md, "Creep")
