//! The controller calls the model every control step: solving must not touch the heap.

use softworm_model::{
    Actuator, ActuatorParams, Characteristic, Geometry, Numerics, SolveError, Target, Tube,
};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[allow(unsafe_code)]
#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn solves_do_not_allocate() {
    let g = Geometry::worm_section(20e-3);
    let mut params = ActuatorParams::with_kevlar(g, &[70.0, -70.0]);
    params.tube = Some(Tube {
        inner_radius_m: 6.5e-3,
    });
    let act = Actuator::new(params, Numerics::default()).unwrap();
    let c = Characteristic::new(act.clone(), 150e3).unwrap();
    let plugged = Actuator::new(
        act.params()
            .clone()
            .with_ends(softworm_model::Ends::Plugged),
        Numerics::default(),
    )
    .unwrap();
    let pc = Characteristic::new(plugged.clone(), 150e3).unwrap();
    let pressures: Vec<f64> = (0..=9).map(|i| i as f64 * 15e3).collect();
    let mut out = vec![Err(SolveError::NotConverged { pressure_pa: 0.0 }); pressures.len()];
    let before = ALLOCS.load(Ordering::SeqCst);
    let r = act.solve(62e3).unwrap();
    let r2 = act.solve_from(&r.state, 63e3).unwrap();
    act.sweep_into(&pressures, &mut out);
    let w = c.solve(100e3, Some(&r2.state)).unwrap();
    let inv = c
        .inverse(
            Target::AnchoringForceN {
                force_n: 1.0,
                friction_coefficient: 0.5,
            },
            150e3,
        )
        .unwrap();
    let inv2 = c.inverse(Target::AxialStretch(0.9), 150e3).unwrap();
    let unreachable = c.inverse(Target::OuterDiameterM(20e-3), 150e3);
    // The resolved model (plugged ends), free and in contact, cold and warm.
    let pr = plugged.solve(140e3).unwrap();
    let pw = plugged.solve_from(&pr.state, 141e3).unwrap();
    let pi = pc
        .inverse(
            Target::AnchoringForceN {
                force_n: 1.0,
                friction_coefficient: 0.5,
            },
            150e3,
        )
        .unwrap();
    let after = ALLOCS.load(Ordering::SeqCst);
    assert!(
        out.iter().all(|r| r.is_ok())
            && w.pressure_pa > 0.0
            && inv.pressure_pa > 0.0
            && inv2.pressure_pa > 0.0
    );
    assert!(unreachable.is_err());
    assert!(pw.state.in_contact() && pw.contact_normal_force_n > pr.contact_normal_force_n);
    assert!(pi.pressure_pa > 0.0);
    assert_eq!(after - before, 0, "heap allocations inside solves");
    // The counter works: a Vec allocates.
    let v: Vec<u8> = Vec::with_capacity(16);
    assert!(ALLOCS.load(Ordering::SeqCst) > after && v.capacity() == 16);
}
