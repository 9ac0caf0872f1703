//! Simulated plant of the four-segment soft worm: what a controller drives when there is
//! no real robot.
//!
//! **Owns**: the pneumatics of every channel (supply, valve, manifold, supply line,
//! segment cavity, dump valve, leaks), the quasi-static mechanics of the body in the tube
//! (gripping, inching, the bend, the tether, the prongs at the end plate), the sensors
//! (manifold pressures, supply pressure, the prong contact switch) and fault injection. It
//! implements [`softworm_hal::PressureRig`], so a controller cannot tell it from a real
//! board, and it exposes the ground [`Truth`] for reports and tests.
//!
//! **Must not touch**: controller logic (it only executes [`softworm_hal::Command`]s),
//! files, clocks, threads, logging. Time advances only through [`Plant::advance`]; the
//! same configuration and seed with the same calls give the same run bit for bit.
//!
//! Units are SI throughout (m, s, Pa, m^3, N, rad, K); pressures are gauge except the
//! internal node pressures, which are absolute (gauge + [`PlantConfig::atmosphere_pa`]).
//!
//! ```
//! use softworm_hal::{Command, PressureRig};
//! use softworm_plant::{Plant, PlantConfig};
//!
//! let mut plant = Plant::new(PlantConfig::paper_worm())?;
//! let mut cmd = Command::VENT_ALL;
//! cmd.vent_mask &= !1; // channel 0, the rear anchor, under pressure control
//! cmd.setpoint_pa[0] = 110e3;
//! plant.send(&cmd)?;
//! for _ in 0..1500 {
//!     plant.advance(1e-3);
//! }
//! assert!(plant.truth().segments[0].gripping);
//! let sample = plant.poll()?.expect("500 Hz sampling");
//! assert!((sample.pressure_pa[0].unwrap() - 110e3).abs() < 2e3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Time stepping
//! `advance(dt)` runs explicit sub-steps of [`PlantConfig::substep_s`] (default 0.25 ms;
//! the last one shorter if `dt` is not a multiple). Each sub-step: pneumatics of every
//! channel, the segment geometry at the new cavity pressures, the mechanics, then faults
//! that are due and sensor samples that are due (both at the sub-step's end time).
//!
//! # Pneumatics (per channel)
//! `supply --valve--> manifold (V_m) --line--> cavity (V_line + V(p))`, with the dump valve
//! from the manifold to atmosphere and any leak from the cavity to atmosphere.
//! - Every restriction is an ISO 6358 orifice ([`iso6358_mass_flow_kg_per_s`]): from
//!   absolute `p1` to `p2`, `q = C p1 rho0 sqrt(T0/T) phi` with `rho0 = 1.185 kg/m^3`,
//!   `T0 = 293.15 K`, `r = p2/p1`, `phi = 1` for `r <= b` (choked), else
//!   `sqrt(1 - ((r - b)/(1 - b))^2)`; reversed when `p2 > p1`.
//! - The gas is isothermal at `temperature_k` with `R = 287.05 J/(kg K)`. Manifold:
//!   `dp/dt = R T q_in / V_m`. Cavity: `dp/dt = R T q_in / (V_line + V(p) + p_abs dV/dp)`,
//!   with `V` and `dV/dp` of the segment at its gauge pressure. The line's restriction sits
//!   at the manifold and its whole gas volume is lumped with the cavity, so the cavity
//!   lags the measured (manifold) pressure both ways: behind it while filling, above it
//!   while venting.
//! - Regulator: opening `o = clamp((p_set - p_m) / band, -1, 1)`; `o > 0` passes
//!   `o q(C, b, p_supply -> p_m)`, `o < 0` passes `|o| q(C, b, p_m -> atm)`. Valve pair:
//!   the inlet opens when `p_m < p_set - deadband` and closes at `p_m >= p_set`; the
//!   exhaust opens when `p_m > p_set + deadband` and closes at `p_m <= p_set`; decisions are
//!   taken every sub-step. A vented channel has its set-point taken as 0 (the board drops
//!   it when it opens the dump valve) and its dump valve (conductance
//!   `vent_conductance_m3_per_s_pa`, the valve's critical ratio) open. When every channel
//!   is vented the board's master supply valve (a 3/2 valve exhausting the valve block's
//!   supply side) closes too: the valves then see atmosphere upstream, so a channel whose
//!   valve is stuck open still empties.
//! - Explicit Euler is kept stable for the tiny manifold by a limiter: each flow is clipped
//!   so that, alone, it would at most equalise the two nodes it joins within the sub-step
//!   (for the regulator: at most bring the manifold to the set-point, where its own loop
//!   closes); each node's new pressure is then clamped to the range spanned by itself and
//!   the nodes it exchanged gas with. Pressure differences up to [`DEAD_ZONE_PA`] (1 uPa)
//!   carry no flow, so settled channels come exactly to rest.
//! - Leak ([`FaultKind::Leak`]): an orifice of the given conductance and critical ratio
//!   [`LEAK_CRITICAL_RATIO`] from the cavity to atmosphere. Supply loss: the supply decays
//!   as `p(t) = p(t0) exp(-(t - t0)/0.2 s)`; regulators then also pass gas back into it.
//!
//! # Segment geometry
//! Each segment's model is the `softworm-model` [`softworm_model::Actuator`] of its
//! [`SegmentConfig::actuator`] with the route's tube around it. At construction the plant
//! tabulates its [`softworm_model::Characteristic`] from 0 to `1.25 supply + 10 kPa`
//! ([`TABLE_HEADROOM`], [`TABLE_MARGIN_PA`]) and never calls the solver again. Volume,
//! length, outer diameter, twist angle and contact normal force are cubic Hermite
//! interpolants of the tabulated values and exact pressure derivatives ([`ShapeTable`]);
//! the compliance `dV/dp` is the derivative of the volume interpolant.
//!
//! Contact onset is a kink (the compliance drops by ~700x, the normal force starts from 0).
//! The plant locates every onset by bisection on the exact model to 1e-9 relative and puts
//! knots on both sides of it, so no interval straddles it; the force is exactly 0 on free
//! intervals and `max(0, interpolant)` on contact intervals. With plugged ends (the default
//! worm) the resolved model's contact then grows node by node, a smaller kink at every node
//! that reaches the tube, and those fall inside table intervals. Against
//! `Characteristic::solve` on the default worm (interval midpoints and quarter points, plus
//! a 10 Pa sweep across each onset; the `interpolation` test, about 2x margin) the largest
//! errors are: volume 2e-4 relative below the 200 kPa supply (2e-3 above it, where the
//! twister balloons and touches the tube at 255 kPa), length 5e-4 relative, compliance 17 %
//! below the supply in the anchors' contact intervals (42 % above it), outer diameter 5 um,
//! twist 0.02 rad (the twister above 240 kPa), contact force 2.7e-2 of the segment's largest
//! tabulated force (2e-4 for the anchors); the contact state is right at every probe.
//! Documented bounds: volume 4e-4 relative below the supply and 5e-3 above, length 1e-3
//! relative, compliance 0.35 relative below the supply and 0.9 above, diameter 10 um, twist
//! 0.05 rad, force 0.06 of the largest. (With uniform ends the errors were 1e-5 to 3e-4
//! relative; knots at every active-set change would restore that for plugged ends.) The
//! length is `axial_stretch * L` as the controller reads it (with plugged ends the middle
//! two-thirds' stretch: within 0.5 % of the end-to-end length).
//!
//! Below 0 Pa the geometry reads as at rest. If the stable branch ends below the table's
//! maximum, its last stable state is the final knot: above it the geometry (and
//! compliance) stay at that state and the segment's latched
//! [`SegmentTruth::over_limit`] flag is set.
//!
//! # The hidden truth (each segment's `actuator.effects`)
//! A segment's [`softworm_model::Effects`] are physics of the plant the controller is not
//! told. Static ones (fiber-angle offset, Gent) are folded into its tables. The
//! time-dependent ones act on the plant's simulated time, each where it belongs:
//! - sensor offset and gain: the channel's gauge reads `gain * p_manifold + offset`;
//! - pneumatic lag `tau`: a restriction at the actuator's inlet. The line's gas stays in
//!   its own node; the actuator fills from it through a laminar restriction of
//!   conductance `cap_a / tau` (`cap_a` the actuator's gas capacity), so it lags the line's
//!   end by `tau` at every pressure, on top of the line's own (ISO 6358) lag. Needs a line
//!   volume above 0;
//! - leak `k`: while the regulator holds, the actuator loses gas the regulator does not
//!   put back; the wall's load is the cavity's pressure less a deficit
//!   `dd/dt = k (p - d)`, reset by a new set-point (one more than
//!   [`NEW_COMMAND_TOLERANCE_PA`] away) or a vent toggled: the model's leak stage
//!   ([`softworm_model::LeakState`]), so the sensor never sees it;
//! - hysteresis (one Prony term) and modulus drift: the wall's effective load and modulus
//!   scale, the model's wall stage ([`softworm_model::WallState`]) on the plant's time.
//!   A drifting segment reads its shape between tables at modulus scales on a 0.5 % grid
//!   ([`MODULUS_GRID`]), linearly in the scale; each table is built (about 0.3 ms) the
//!   first time the drift reaches it, so the plant never solves more than the run needs
//!   (where the model fails at some modulus, the nearest good table is used).
//!
//! The shape (volume, compliance, geometry, contact) is read at the wall's load; the
//! end-cap force and [`SegmentTruth::cavity_pa`] are the actuator's gas pressure. A plant
//! without time-dependent effects runs the same code as before they existed, bit for bit
//! (the `effects` test holds a fingerprint of it).
//!
//! [`PlantConfig::bench`] gives one segment free, out of the tube, on the same channel and
//! table code: the paper's characterisation rig (`wormctl sim characterize` runs it).
//!
//! # Mechanics (quasi-static, along the path coordinate `s`)
//! The tube: straight `straight_in_m`, a bend of centre-line radius `bend_radius_m` over
//! `bend_angle_rad`, straight `straight_out_m`, then the plate at
//! `s_end` = [`TubeRoute::end_m`]. The body, rear to front: segment 0, its connector,
//! segment 1, ..., the last segment, its connector (the twister's end plug), the prongs
//! (`prong_length_m`). It starts at rest with its rear end at `start_rear_m`. There is no
//! inertia: every sub-step each segment `k`, in order rear to front, tries to change its
//! length by `delta = lambda_k(p_k) L_k - l_k`:
//! - Either everything behind it moves backward by `delta` or everything in front moves
//!   forward by `delta` (reversed for `delta < 0`), whichever side resists less (the front
//!   side on a tie). Side resistance = sum over its segments of `mu_s N` if the segment
//!   touches the wall (`N` = model contact normal force; `mu_k N` if it slid in the
//!   previous update) or `segment_drag_n` if not, plus `bend_drag_n` for each segment
//!   overlapping the bend; plus, for the rear side moving forward, the tether tension
//!   `tether_drag_n_per_m * s_rear * exp(tether_capstan_friction * wrap)` with `wrap` the
//!   part of the bend angle behind the rear end; plus, for the front side moving forward,
//!   infinity while the prong tips are at the plate and not aligned, or fully inserted.
//!   Resistances are evaluated at the positions at the start of the sub-step; the segment
//!   that changes length is on neither side.
//! - The segment can push (or pull) with its end-cap force `p pi a^2` (`= p V / l`). If
//!   even the easier side resists more, it stalls: its actual length stays and the
//!   difference is retried every sub-step. A stall is counted once per episode, when the
//!   lag first reaches [`STALL_COUNT_MIN_M`] (0.5 mm), since near 0 Pa the end-cap force
//!   vanishes and every deflating segment lags by a few micrometres.
//! - A gripping segment on the side that moves slides: a slip, counted once per episode
//!   (slides less than [`SLIP_EPISODE_GAP_S`] apart belong to one episode) once it has slid
//!   [`SLIP_COUNT_MIN_M`] (0.1 mm) in it: an actuator behind a pneumatic lag creeps towards
//!   its pressure for ever, and micrometres of that are not a lost grip.
//! - A front-side move that would carry the tips past their limit stops at the limit; the
//!   rest is retried (and then meets the infinite resistance).
//! - The pneumatic volume follows the free characteristic even while a segment stalls.
//! - A pull on the tether ([`Plant::set_tether_pull_n`], default 0: none) acts at the rear
//!   end, backward, on the same footing as the tether's tension: it is added to the rear
//!   side's resistance when that side would move forward and taken off it (down to 0)
//!   when it would move backward. After the segments' length changes, if it exceeds the
//!   whole body's resistance (the sum above over every segment: static friction, kinetic
//!   for segments that slid in the last update), the body slides backward by
//!   [`PULL_SLIDE_SPEED_M_PER_S`] times the sub-step: a slide of every gripping segment,
//!   counted as a slip as above. The tether's own drag and capstan friction lie between
//!   the puller and the rear end, so they are not on this side of the pull; a rear end
//!   pulled out of the tube (`s < 0`) keeps its friction (the model has no tube mouth).
//!
//! Prongs: the last segment's end twist `theta` turns the prong pair (180 deg apart); they
//! are aligned when `theta - hole_offset_rad`, reduced modulo pi to (-pi/2, pi/2], is
//! within `align_tolerance_rad`. Unaligned tips stop at `s_end`; aligned ones may go to
//! `s_end + insert_depth_m`, where the twister's face is home. Prongs in the holes (tips
//! past `s_end`) cannot turn, so alignment holds until they are withdrawn. The contact
//! switch ([`Truth::tip_contact`], [`softworm_hal::Sample::tip_contact`]) is closed while
//! unaligned tips are at the plate or the face is home (within [`CONTACT_TOLERANCE_M`]);
//! [`Truth::peg_inserted`] is true while aligned tips are at least `0.9 insert_depth_m`
//! past the plate.
//!
//! # Sensors
//! At every multiple of `1 / rate_hz` (from t = 0, when the first sample is taken) the
//! manifold gauge pressure of every channel, and the supply if `supply_sensor`, is read
//! with gaussian noise of std `noise_pa` and rounded to a multiple of `quantum_pa`. The
//! sample is stamped with that nominal time and a `seq` that counts every sample taken;
//! `poll` returns the newest one not yet returned (older unpolled ones are lost, visible as
//! a gap in `seq`). Dropout makes a channel's reading `None`; freeze repeats its last
//! reported value. The noise comes from a ChaCha8 generator seeded with
//! [`PlantConfig::seed`], one normal per channel and sample (faulty or not), so the seed
//! changes the readings and nothing else. A tether encoder (`tether_quantum_m`, on by
//! default at 0.01 mm) reads the rear end's path coordinate without noise, rounded to its
//! resolution, into `Sample::travel_m`.
//!
//! # The default worm ([`PlantConfig::paper_worm`])
//! Rear to front: rear anchor (fibers +-70 deg, 25 mm), extender (+-7 deg, 40 mm), front
//! anchor (+-70 deg, 25 mm), twister (one family at +10 deg, 30 mm); all inner radius
//! 3 mm, wall 1 mm, neo-Hookean with Kevlar; 4 mm connectors. Regulators
//! `C = 0.05 dm^3/(s bar)`, `b = 0.3`, band 5 kPa; 0.5 mL manifolds; lines of 1.5 m x 2 mm
//! bore (4.7 mL, `C = 0.03 dm^3/(s bar)`, `b = 0.3`); dump valves `0.05 dm^3/(s bar)`;
//! supply 200 kPa. Sensors 0.3 kPa noise, 0.1 kPa steps, 500 Hz, supply sensor on. Tube
//! 6.5 mm inner radius, 220 mm straight, 40 mm-radius 90 deg bend, 100 mm straight; holes
//! at -30 deg, 6 deg tolerance, 4 mm deep. `mu_s = 0.6`, `mu_k = 0.45`, drag 0.02 N per
//! segment and 0.05 N extra in the bend, tether 0.3 N/m with capstan coefficient 0.3,
//! 5 mm prongs, rear end at 5 mm. The anchors (plugged ends) touch the 13 mm tube at
//! 91.06 kPa (then 0.24-0.32 N/kPa of normal force: 2.17 N at 100 kPa, 8.37 N at 120;
//! `wormctl model grip`; the uniform model said 80.4 kPa and 0.47 N/kPa) and shorten by 2.9 mm; the extender lengthens by 11.8 mm
//! at 100 kPa; the twister turns -78 deg at 62.5 kPa. Filling a segment to 110 kPa takes
//! ~0.3 s; venting it below 1 kPa about as long.
//!
//! # Speed
//! `benches/plant.rs`, default worm, one core of the 2-core CI machine: `advance(1 ms)`
//! (four sub-steps) takes about 0.19 us with every channel holding and 0.6 us while
//! crawling (channels filling and venting, the body moving every sub-step). Of the latter,
//! per a profile: ~30 % the channel steps (two or three ISO flows, each a division and a
//! square root), ~25 % the mechanics update, ~15 % the geometry interpolation, ~15 % the
//! sub-step loop itself, the rest sensors and the truth. Settled channels and a body at
//! rest are skipped exactly (no flow, no move), which is what makes holding cheap.
//! Construction takes 1 to 1.5 ms (four tabulations of the exact model).

pub mod bench;
mod config;
mod hidden;
mod mechanics;
mod plant;
mod pneumatics;
mod sensor;
mod shape;

pub use config::{
    ConfigError, DM3_PER_S_BAR, FaultKind, FaultSpec, LineConfig, MechanicsConfig, PlantConfig,
    PlateConfig, SegmentConfig, SensorConfig, TubeRoute, ValveConfig,
};
pub use hidden::{MODULUS_GRID, NEW_COMMAND_TOLERANCE_PA};
pub use mechanics::{
    CONTACT_TOLERANCE_M, PULL_SLIDE_SPEED_M_PER_S, SLIP_COUNT_MIN_M, SLIP_EPISODE_GAP_S,
    STALL_COUNT_MIN_M,
};
pub use plant::{
    Plant, PlantError, SUPPLY_LOSS_TIME_CONSTANT_S, SegmentTruth, TABLE_HEADROOM, TABLE_MARGIN_PA,
    Truth,
};
pub use pneumatics::{
    DEAD_ZONE_PA, GAS_CONSTANT_J_PER_KG_K, ISO_REFERENCE_DENSITY_KG_PER_M3,
    ISO_REFERENCE_TEMPERATURE_K, LEAK_CRITICAL_RATIO, iso6358_mass_flow_kg_per_s,
};
pub use shape::{Shape, ShapeTable};
