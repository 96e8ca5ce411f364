//! The APT writer: a tool path as CL data (`UNITS/MM`, `MULTAX`, `CUTTER/`, `INTOL`/`OUTTOL`,
//! `RAPID`, `FEDRAT/`, `GOTO/x,y,z,i,j,k`, `DELAY/`, `FINI`).

use crate::plan::Toolpath;
use crate::profile::MachineProfile;
use crate::program::{Blocks, Motion};
use crate::tool::Tool;

/// Writes a tool path as CL data that [`parse`](super::parse) reads back to the same tool path.
pub fn write(
    toolpath: &Toolpath,
    tool: Option<&Tool>,
    profile: &MachineProfile,
) -> Result<String, String> {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "$$ CL data written by OGA: tool tip x,y,z in mm, unit tool axis i,j,k"
    );
    let _ = writeln!(out, "UNITS/MM");
    let _ = writeln!(out, "MULTAX");
    if let Some(t) = tool {
        let r = t.tube_radius_mm;
        let _ = writeln!(out, "CUTTER/{},{}", 2.0 * (t.torus_radius_mm + r), r);
    }
    if let Some(t) = &toolpath.tolerance {
        let _ = writeln!(out, "INTOL/{}", t.position_mm);
        let _ = writeln!(out, "OUTTOL/{}", t.position_mm);
    }
    let mut feed = None;
    for b in 0..toolpath.blocks.len() {
        let motion = Blocks::kind(toolpath, b, profile)?;
        let block = &toolpath.blocks[b];
        let poses = Blocks::poses_to_write(toolpath, b);
        let first = block.poses.len() - poses.len();
        for (i, p) in poses.iter().enumerate() {
            match motion {
                Motion::Rapid => {
                    let _ = writeln!(out, "RAPID");
                }
                Motion::Feed(_) => {
                    let f = block.feed_into(first + i);
                    if feed != Some(f) {
                        let _ = writeln!(out, "FEDRAT/{f},MMPM");
                        feed = Some(f);
                    }
                }
            }
            let _ = writeln!(
                out,
                "GOTO/{},{},{},{},{},{}",
                p[0], p[1], p[2], p[3], p[4], p[5]
            );
        }
        let dwell = block.dwell_s;
        if dwell > 0.0 {
            let _ = writeln!(out, "DELAY/{dwell}");
        }
    }
    let _ = writeln!(out, "FINI");
    Ok(out)
}
