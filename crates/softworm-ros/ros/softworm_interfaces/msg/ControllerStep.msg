# One control step of softworm's gait controller: what it read and what it commanded.
# Recorded on <namespace>/controller_steps by `wormctl sim tube-run --mcap` and by wormd,
# so `wormctl replay` can feed the run back through the controller and compare its
# commands bit for bit.
uint64 step
# The step's time on the controller's clock (s).
float64 time_s
# What was done to the controller since the step before, in order, each as JSON: built
# (with its whole setup), a request, a plan adopted, a fault from outside.
string[] events
# A new sample was read at this step; the sample's fields follow.
bool has_sample
uint32 seq
float64 sample_time_s
# Manifold pressure per rig channel (Pa); bit i of pressure_valid set: channel i has one.
float64[8] pressure_pa
uint8 pressure_valid
bool has_supply
float64 supply_pa
bool tip_contact
bool has_travel
float64 travel_m
# The command: set-point per rig channel (Pa); bit i of vent_mask set: channel i vented.
float64[8] setpoint_pa
uint8 vent_mask
