//! The G-code writer: a tool path in machine axes (`G0`/`G1 X Y Z A C F`, `G4 P`, `G64 P`).

use crate::kinematics::{ikt, Joints};
use crate::plan::{pose_of, Toolpath};
use crate::profile::MachineProfile;
use crate::program::{degrees, Blocks, Motion};

/// Writes a tool path as G-code in machine axes: every pose through the IKT with the branch
/// continuity of the planner, so that the planner reads back the same axis positions; a
/// change of feed inside a block as a new `F`, a tolerance as `G64 P`.
pub fn write(toolpath: &Toolpath, profile: &MachineProfile) -> Result<String, String> {
    use std::fmt::Write;
    let table = profile.table_height_mm;
    let mut out = String::new();
    let _ = writeln!(out, "%");
    let _ = writeln!(
        out,
        "(G-code written by OGA: machine axes X Y Z in mm, A C in degrees, F tool-tip feed in mm/min)"
    );
    let _ = writeln!(out, "G90 G21 G94");
    if let Some(t) = &toolpath.tolerance {
        let _ = writeln!(out, "G64 P{}", t.position_mm);
    }
    let mut prev_ac = (0.0, 0.0);
    let mut feed = None;
    // The machine axes of pose `i` of block `b`: as given, or by the IKT with branch continuity.
    let axes_of = |b: usize, i: usize, prev_ac: &mut (f64, f64)| -> Joints {
        let block = &toolpath.blocks[b];
        let q = match &block.joints {
            Some(j) => j[i],
            None => ikt(table, &pose_of(&block.poses[i]), *prev_ac),
        };
        *prev_ac = (q[3], q[4]);
        q
    };
    for b in 0..toolpath.blocks.len() {
        let motion = Blocks::kind(toolpath, b, profile)?;
        // The planner's IKT walks the previous block's last pose first, then this block's.
        if b > 0 {
            let last = toolpath.blocks[b - 1].poses.len() - 1;
            axes_of(b - 1, last, &mut prev_ac);
        }
        let block = &toolpath.blocks[b];
        let all = block.poses.len();
        let first_written = all - Blocks::poses_to_write(toolpath, b).len();
        for i in 0..all {
            let q = axes_of(b, i, &mut prev_ac);
            if i < first_written {
                continue;
            }
            let (x, y, z) = (q[0], q[1], q[2]);
            let (a, c) = (degrees::write(q[3]), degrees::write(q[4]));
            match motion {
                Motion::Rapid => {
                    let _ = writeln!(out, "G0 X{x} Y{y} Z{z} A{a} C{c}");
                }
                Motion::Feed(_) if feed != Some(block.feed_into(i)) => {
                    let f = block.feed_into(i);
                    feed = Some(f);
                    let _ = writeln!(out, "G1 X{x} Y{y} Z{z} A{a} C{c} F{f}");
                }
                Motion::Feed(_) => {
                    let _ = writeln!(out, "G1 X{x} Y{y} Z{z} A{a} C{c}");
                }
            }
        }
        let dwell = block.dwell_s;
        if dwell > 0.0 {
            let _ = writeln!(out, "G4 P{dwell}");
        }
    }
    let _ = writeln!(out, "M30");
    let _ = writeln!(out, "%");
    Ok(out)
}
