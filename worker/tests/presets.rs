//! Search presets (issue 12): `paper` keeps the search as it was before presets, bit for bit;
//! `extended` keeps, per segment, the best of several searches: `both`, `kf`, `kp` and the coarse
//! (multi-rate) `kf` and `kp` searches for `both`; the case with `levels` and with
//! `coarse_levels` for `kp` and `kf`.

use oga_api::spec::{JobSpec, PartialAxes};
use oga_engine::axis::Gains;
use oga_engine::axis::PerAxis;
use oga_engine::profile::MachineProfile;
use oga_engine::search::{Case, Member, Objective, Preset, Schedule};
use oga_worker::job::{run_job, JobOutcome};
use oga_worker::offline::example_wave;

fn run(spec: &JobSpec) -> JobOutcome {
    let profile = spec.validate().unwrap();
    run_job(spec, profile, &mut |_, _| {}).unwrap()
}

/// `K*` with the given (KP, KF) on Y, Z and A and the profile's defaults elsewhere.
fn gains_yza(y: (f64, f64), z: (f64, f64), a: (f64, f64)) -> PartialAxes<Gains> {
    let mut g: PerAxis<Gains> = MachineProfile::mikron_ucp710()
        .axes
        .map(|_, p| p.default_gains);
    let gains = |(kp, kf)| Gains { kp, kf };
    (g.y, g.z, g.a) = (gains(y), gains(z), gains(a));
    PartialAxes::from_all(&g)
}

/// The paper's fixed gains on Y, Z and A as `K*`.
fn paper_gains() -> PartialAxes<Gains> {
    gains_yza((1.2, 0.9), (1.8, 0.8), (1.0, 0.9))
}

/// FNV-1a over the bits of every gain of every sample.
fn digest(schedule: &Schedule) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for row in schedule {
        for (_, g) in row.iter() {
            for bits in [g.kp.to_bits(), g.kf.to_bits()] {
                for byte in bits.to_le_bytes() {
                    h = (h ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3);
                }
            }
        }
    }
    h
}

/// `wave --passes 1`, the paper's gains, three levels per gain (729 combinations per step).
fn short_both() -> JobSpec {
    let mut spec = example_wave(1);
    spec.reference_gains = Some(paper_gains());
    spec.search.case = Case::Both;
    spec.search.levels = vec![-1, 0, 1];
    spec
}

#[test]
fn the_paper_preset_gives_the_schedule_of_the_search_before_presets_bit_for_bit() {
    let mut spec = short_both();
    spec.search.preset = Preset::Paper;
    // Measured at commit dcbf513, the last one before presets existed, when every search
    // measured against the chords.
    spec.search.objective = Objective::Chords;
    let o = run(&spec);
    assert_eq!(digest(&o.schedule), 0x5a63_03a6_5d92_a6b4);
    assert_eq!(o.report.oga.mean_abs_um.to_bits(), 0x3fed_16a0_19f0_3ca1);
    assert_eq!(o.report.search.searches_per_segment, 1);
    assert!(o
        .report
        .segments
        .per_segment
        .iter()
        .all(|s| s.member.is_none()));
}

/// The calibrated best fixed gains of `wave --passes 1` (`K*` of case `kf`, printed by
/// `oga-worker run`), given so the test skips the calibration.
fn calibrated_gains() -> PartialAxes<Gains> {
    gains_yza((2.5, 0.79), (2.7, 0.78), (2.7, 0.78))
}

#[test]
fn extended_both_is_never_worse_than_kp_or_kf_on_wave() {
    for (name, gains) in [("paper", paper_gains()), ("calibrated", calibrated_gains())] {
        let mut spec = short_both();
        spec.reference_gains = Some(gains);
        let mut run_case = |case: Case, preset: Preset| {
            spec.search.case = case;
            spec.search.preset = preset;
            run(&spec).report
        };
        let kp = run_case(Case::Kp, Preset::Extended).oga.mean_abs_um;
        let kf = run_case(Case::Kf, Preset::Extended).oga.mean_abs_um;
        let paper = run_case(Case::Both, Preset::Paper).oga.mean_abs_um;
        let extended = run_case(Case::Both, Preset::Extended);
        let e = extended.oga.mean_abs_um;
        assert!(
            e <= kp.min(kf).min(paper),
            "{name}: extended both {e} µm, kp {kp}, kf {kf}, paper's both {paper}"
        );
        assert_eq!(extended.oga.violations, 0, "{name}");
        assert_eq!(
            extended.search.searches_per_segment,
            Member::BOTH_PORTFOLIO.len()
        );
        for s in &extended.segments.per_segment {
            let kept = s.member.expect("every segment names the search kept");
            let best = s
                .searches
                .iter()
                .min_by(|a, b| a.mean_abs_um.total_cmp(&b.mean_abs_um))
                .unwrap();
            let members: Vec<Member> = s.searches.iter().map(|m| m.member).collect();
            assert_eq!(
                members,
                Member::BOTH_PORTFOLIO,
                "{name}: every search, in member order"
            );
            assert_eq!(kept, best.member, "{name}: the lowest error is kept");
        }
        if name == "calibrated" {
            // Measured (3 levels per gain): extended kp 0.532, extended kf 0.180, the paper's both
            // 0.294, extended both 0.138 µm (REF 2.297). The greedy both loses to kf here; that
            // is what the portfolio is for.
            assert!(paper > kf, "{name}: the paper's both {paper} µm vs kf {kf}");
            assert!(e < kf, "{name}: extended {e} µm vs kf {kf}");
        }
    }
}

#[test]
fn the_coarse_search_lets_kp_climb_further_than_the_paper_search_on_wave() {
    // KP must climb far from the paper's gains; with `levels` it moves at most δ0 per sample.
    let mut spec = short_both();
    spec.search.case = Case::Kp;
    spec.search.preset = Preset::Paper;
    let paper = run(&spec).report;
    spec.search.preset = Preset::Extended;
    let extended = run(&spec).report;
    let (p, e) = (paper.oga.mean_abs_um, extended.oga.mean_abs_um);
    assert_eq!(extended.search.searches_per_segment, 2);
    let kept: Vec<Option<Member>> = extended
        .segments
        .per_segment
        .iter()
        .map(|s| s.member)
        .collect();
    assert_eq!(kept, [Some(Member::KpCoarse)], "paper {p} µm, extended {e}");
    // Measured (3 levels): the paper's kp 7.78 µm, the extended kp 1.99 µm (REF 12.81).
    assert!(e < 0.5 * p, "extended kp {e} µm vs the paper's kp {p}");
    assert_eq!(extended.oga.violations, 0);
}

#[test]
fn a_jobs_own_members_replace_the_presets_and_the_report_names_them() {
    let mut spec = example_wave(1);
    spec.reference_gains = Some(calibrated_gains());
    spec.search.case = Case::Kf;
    spec.search.members = Some(vec![Member::KfChords, Member::Kf]);
    let o = run(&spec);
    let r = &o.report;
    assert_eq!(r.search.searches_per_segment, 2);
    assert_eq!(r.search.members, [Member::KfChords, Member::Kf]);
    assert_eq!(r.search.objective, Objective::Path);
    for s in &r.segments.per_segment {
        let members: Vec<Member> = s.searches.iter().map(|m| m.member).collect();
        assert_eq!(
            members,
            [Member::KfChords, Member::Kf],
            "in the job's order"
        );
        let best = s
            .searches
            .iter()
            .min_by(|a, b| a.mean_abs_um.total_cmp(&b.mean_abs_um))
            .unwrap();
        assert_eq!(s.member, Some(best.member), "the lowest error is kept");
    }
    // The two searches are not one: against the chords, `kf_chords` chooses otherwise, and
    // its piece measures otherwise against the path.
    assert!(
        r.segments
            .per_segment
            .iter()
            .any(|s| s.searches[0].mean_abs_um != s.searches[1].mean_abs_um),
        "{r}"
    );
    let kept: Vec<Member> = r.kept_per_search().into_iter().map(|(m, _)| m).collect();
    assert_eq!(kept, [Member::KfChords, Member::Kf]);
    let prepass = o.prepared.prepass.as_ref().expect("restart: prepass");
    let searched: Vec<Member> = prepass.members.iter().map(|m| m.member).collect();
    assert_eq!(searched, [Member::KfChords, Member::Kf]);
    assert!(r.oga.mean_abs_um < r.reference.mean_abs_um, "{r}");
    assert_eq!(r.oga.violations, 0);
}
