//! The machine the engine's tests run on: the built-in profile, the `wave` tool and the default
//! search window (50 samples behind, 25 ahead).

use oga_engine::axis::{Gains, PerAxis};
use oga_engine::contour::Window;
use oga_engine::plan::{plan, Toolpath};
use oga_engine::profile::MachineProfile;
use oga_engine::trajectory::{Machine, Trajectory};
use oga_engine::wave::{self, WaveOptions};

/// The built-in machine planning `path`, with the tool of the `wave` of `options`.
pub fn wave_machine_on(options: &WaveOptions, path: &Toolpath) -> Machine {
    let profile = MachineProfile::mikron_ucp710();
    let trajectory = Trajectory::from_plan(plan(&profile, path).unwrap());
    Machine::new(
        profile,
        wave::tool(options),
        Window {
            behind: 50,
            ahead: 25,
        },
        trajectory,
    )
}

/// The built-in machine on the `wave` of `options`.
pub fn wave_machine(options: &WaveOptions) -> Machine {
    wave_machine_on(options, &wave::toolpath(options))
}

/// The paper's fixed gains on Y, Z and A (the profile's defaults elsewhere), as `K*`.
#[allow(dead_code)] // not every test crate that shares this module takes them
pub fn paper_gains() -> PerAxis<Gains> {
    let mut g = MachineProfile::mikron_ucp710()
        .axes
        .map(|_, p| p.default_gains);
    g.y = Gains { kp: 1.2, kf: 0.9 };
    g.z = Gains { kp: 1.8, kf: 0.8 };
    g.a = Gains { kp: 1.0, kf: 0.9 };
    g
}
