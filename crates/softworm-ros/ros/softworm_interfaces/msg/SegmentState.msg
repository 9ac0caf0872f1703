# One segment of the worm, as the daemon sees it (SI units, REP 103).
string name                    # as in worm.toml, ROS form (rear_anchor, extender, ...)
float64 pressure_pa            # measured at the valve manifold (gauge); NaN when no reading
float64 setpoint_pa            # the set-point the rig has (gauge): what the board acknowledged; 0 when vented; NaN while unknown
float64 commanded_pa           # the set-point the controller asks for (gauge); 0 when vented
bool vented                    # the channel's dump valve is open
float64 predicted_stretch      # the model's axial stretch at the measured pressure
float64 predicted_diameter_m   # the model's outer diameter at the measured pressure
float64 predicted_twist_rad    # the model's twist angle at the measured pressure
bool contact                   # the model says the segment presses on the tube
