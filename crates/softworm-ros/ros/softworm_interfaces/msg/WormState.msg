# The worm and its daemon, published on `state` at 50 Hz.
uint8 DISTANCE_MODEL=0         # distance estimated from the model at the measured pressures
uint8 DISTANCE_SIM_TRUTH=1     # distance from the simulated plant's truth

std_msgs/Header header
uint8 lifecycle_id             # lifecycle_msgs/State id (1 unconfigured, 2 inactive, 3 active, ...)
string lifecycle_label         # lifecycle_msgs/State label
string mode                    # idle, running, paused, holding, manual, done, stopped, faulted
string stage                   # the gait stage ("extend", "twist", ...)
SegmentState[] segments        # rear to front
uint32 cycles                  # completed crawl cycles since configure
float64 distance_m             # distance crawled since configure
uint8 distance_source          # DISTANCE_MODEL or DISTANCE_SIM_TRUTH
bool at_plate                  # the prong tips have touched the end plate
bool inserted                  # the prongs are in (the controller's belief)
bool tip_contact               # the prong contact switch
bool link_connected            # samples arrive from the rig
string link_status             # the link in words
string[] faults                # active (latched) faults, until cleared or reconfigured
uint64 goal_id                 # the running goal; 0 = none
string goal_kind               # "crawl", "insert" or ""
string recording_state         # the recording: off, ok, stopped, disk full
string recording_detail        # why it stopped ("" while it records)
uint32 loop_stalls             # control-loop periods longer than the stall threshold, since start
float64 loop_longest_period_s  # the longest control-loop period since start
uint64 loop_overruns           # iterations started more than half a period late, since start
string[] surface_names         # the daemon's surfaces (ros, ipc, foxglove)
string[] surface_states        # per surface: starting, up, restarting, failed, stopped
uint32[] surface_restarts      # per surface: times restarted
string fatal                   # why the daemon is ending ("" while it runs)
