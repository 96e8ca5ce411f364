//! Drive simulator throughput (axis-samples per second per core) and one contact-point +
//! distance evaluation.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use oga_engine::axis::Axis;
use oga_engine::axis::Gains;
use oga_engine::contour::{ReferencePath, Window};
use oga_engine::drive::{DriveParams, DriveSample};
use oga_engine::plan::plan;
use oga_engine::profile::MachineProfile;
use oga_engine::wave::{self, WaveOptions};

fn drive(c: &mut Criterion) {
    let profile = MachineProfile::mikron_ucp710();
    let params = DriveParams::new(&profile, Axis::Y);
    let setpoints: Vec<f64> = (0..1000).map(|k| 20.0 * (k as f64 * 0.006).sin()).collect();
    let mut out = vec![DriveSample::default(); setpoints.len()];
    let mut group = c.benchmark_group("drive");
    group.throughput(Throughput::Elements(setpoints.len() as u64));
    group.bench_function("ipo_samples", |b| {
        b.iter(|| {
            let mut s = params.at_rest(0.0);
            params.run(
                &mut s,
                black_box(&setpoints),
                |_| Gains { kp: 1.2, kf: 0.9 },
                &mut out,
            );
            black_box(out[999].position)
        })
    });
    group.finish();
}

fn contact(c: &mut Criterion) {
    let profile = MachineProfile::mikron_ucp710();
    let options = WaveOptions::default();
    let planned = plan(&profile, &wave::toolpath(&options)).unwrap();
    let tool = wave::tool(&options);
    let reference = ReferencePath::new(profile.table_height_mm, &tool, &planned.setpoints);
    let k = reference.len() / 2;
    let window = Window {
        behind: 50,
        ahead: 25,
    };
    let offset = oga_engine::Vector3::new(0.0, -0.05, 0.01);
    let cl: Vec<_> = (k - 1..=k + 1)
        .map(|i| reference.cl.points()[i] + offset)
        .collect();
    let u = reference.u[k];
    c.bench_function("contact_point_and_distance", |b| {
        b.iter(|| {
            let cc = reference.simulated_contact(&tool, k, &cl[0], &cl[1], &cl[2], black_box(&u));
            black_box(reference.contour_error(&cc, k, window))
        })
    });
}

criterion_group!(benches, drive, contact);
criterion_main!(benches);
