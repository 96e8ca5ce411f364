//! The modal state of the APT reader between statements (units, `MULTAX`, feed, spindle speed,
//! tool, frames, tolerances, a pending `CIRCLE/`) and [`Reader::apply`], one arm per statement
//! [`Kind`]. Poses go through `MCS ∘ TRACUT` into the workpiece frame of docs/model.md §5; arcs
//! become chords within the tolerance (`program::arc`).

use super::statement::{
    cutter, feed, no_arguments, numbers, spindle_speed, tool_data, Band, Feed, FrameWord, Kind,
    Statement,
};
use super::MM_PER_INCH;
use crate::plan::{StopCause, MAX_DWELL_S};
use crate::profile::MachineProfile;
use crate::program::arc::{
    Arc, DEFAULT_TOLERANCE_MM, MIN_TOLERANCE_MM, RADIUS_MISMATCH_MM, RADIUS_MISMATCH_RELATIVE,
};
use crate::program::frame::Frame;
use crate::program::{number, Blocks, Motion, Notes, Program, ProgramError, STOP_REST_S};
use crate::tool::Tool;
use nalgebra::Vector3;

/// An arc announced by `CIRCLE/`, waiting for the `GOTO` of its end, in the workpiece frame.
#[derive(Clone, Copy, Debug)]
struct PendingArc {
    centre: Vector3<f64>,
    axis: Vector3<f64>,
    /// The radius as written, mm.
    radius: f64,
    /// Where the `CIRCLE` statement stands (line, column) and its word, for errors.
    at: (usize, usize),
}

/// The state of the reader between statements.
pub(super) struct Reader {
    scale: f64,
    multax: Option<bool>,
    feed: Option<Feed>,
    /// Spindle speed, rev/min, when known (`SPINDL/RPM,n`).
    rpm: Option<f64>,
    /// The last speed given, for `SPINDL/ON` after `SPINDL/OFF`.
    last_rpm: Option<f64>,
    rapid_next: bool,
    /// Tool axis of the last move, in the program's frame.
    axis: [f64; 3],
    tool: Option<Tool>,
    /// The tool of `CUTTER/`, which wins over `TLDATA/`.
    cutter_given: bool,
    blocks: Blocks,
    moves: usize,
    /// `MCS/` or `MSYS/`, and `TRACUT/`: poses go through `mcs ∘ tracut`.
    mcs: Frame,
    tracut: Frame,
    intol: f64,
    outtol: f64,
    arc: Option<PendingArc>,
    /// The line of `FINI`, after which no statement may follow.
    ended: Option<usize>,
    pub(super) notes: Notes,
}

impl Reader {
    pub(super) fn new(profile: &MachineProfile) -> Self {
        Reader {
            scale: 1.0,
            multax: None,
            feed: None,
            rpm: None,
            last_rpm: None,
            rapid_next: false,
            axis: [0.0, 0.0, 1.0],
            tool: None,
            cutter_given: false,
            blocks: Blocks::new(profile),
            moves: 0,
            mcs: Frame::IDENTITY,
            tracut: Frame::IDENTITY,
            intol: 0.0,
            outtol: 0.0,
            arc: None,
            ended: None,
            notes: Notes::default(),
        }
    }

    /// Applies one statement; a statement after `FINI` is refused.
    pub(super) fn apply(&mut self, st: &Statement) -> Result<(), ProgramError> {
        if let Some(line) = self.ended {
            let message = format!("statement after the end of the program (line {line})");
            return Err(st.word_error(message));
        }
        match st.kind {
            Kind::Goto => self.move_to(st, false)?,
            Kind::From => self.move_to(st, true)?,
            Kind::Rapid => {
                no_arguments(st)?;
                self.rapid_next = true;
            }
            Kind::Feed => self.fedrat(st)?,
            Kind::Multax => self.multax_mode(st)?,
            Kind::Units => self.units(st)?,
            Kind::Circle => self.circle(st)?,
            Kind::Tolerance(band) => self.tolerance(st, band)?,
            Kind::Frame(which) => self.coordinate_frame(st, which)?,
            Kind::Delay => {
                let seconds = self.delay(st)?;
                let rested = self.blocks.dwell(seconds);
                self.note_rest(rested, "DELAY");
            }
            Kind::Stop => {
                let rested = self.blocks.rest(StopCause::ProgramStop, STOP_REST_S);
                self.note_rest(rested, "STOP");
            }
            Kind::OptionalStop => {
                let rested = self.blocks.rest(StopCause::OptionalStop, 0.0);
                self.note_rest(rested, "OPSTOP");
            }
            Kind::End => {
                self.no_pending_arc()?;
                // `END` stops the machine at the end of a section; `FINI` ends the program.
                let rested = self.blocks.rest(StopCause::End, 0.0);
                self.note_rest(rested, "END");
            }
            Kind::Fini => {
                self.no_pending_arc()?;
                self.ended = Some(st.line());
            }
            Kind::Cutter => {
                self.tool = Some(cutter(st, &st.args, self.scale)?);
                self.cutter_given = true;
            }
            Kind::ToolData => self.tldata(st)?,
            Kind::LoadTool => self.loadtl(st)?,
            Kind::OffOnly(why) => self.off_only(st, why)?,
            Kind::Spindle => {
                self.spindle(&st.args);
                self.notes.ignored(&st.name);
            }
            Kind::Ignored => self.notes.ignored(&st.name),
            Kind::Refused(why) => return Err(st.word_error(why)),
            Kind::Unsupported => {
                return Err(st.word_error(
                    "unsupported statement (docs/reference.md, \"Programs\", lists the APT words \
                     OGA applies, accepts and refuses)",
                ))
            }
        }
        Ok(())
    }

    /// The program read: every arc must have its end.
    pub(super) fn finish(self) -> Result<Program, ProgramError> {
        self.no_pending_arc()?;
        Ok(Program {
            toolpath: self.blocks.finish(),
            tool: self.tool,
            notes: self.notes,
        })
    }

    /// A rest after the last move, listed as applied under `word`; before the first move it has
    /// no effect and is listed as ignored.
    fn note_rest(&mut self, rested: bool, word: &str) {
        if rested {
            self.notes.applied(word);
        } else {
            self.notes
                .ignored(&format!("{word} (before the first move)"));
        }
    }

    /// A `CIRCLE/` waiting for its end is an error at any statement but a `GOTO`.
    fn no_pending_arc(&self) -> Result<(), ProgramError> {
        match self.arc {
            Some(arc) => Err(arc_without_end(arc)),
            None => Ok(()),
        }
    }

    /// `GOTO/` or `FROM/` (`from`): a move to the pose, or the chords of a pending arc to it.
    fn move_to(&mut self, st: &Statement, from: bool) -> Result<(), ProgramError> {
        let values = numbers(st, &st.args)?;
        let raw = self.pose(st, &values)?;
        let pose = self.mcs.after(&self.tracut).pose(&raw);
        let rapid = std::mem::take(&mut self.rapid_next);
        let motion = if from {
            if self.moves > 0 {
                return Err(
                    st.word_error("FROM gives the start position and must come before every GOTO")
                );
            }
            self.no_pending_arc()?;
            Motion::Rapid
        } else if rapid {
            if self.arc.is_some() {
                return Err(st.word_error("an arc cannot be a rapid move"));
            }
            Motion::Rapid
        } else {
            Motion::Feed(self.feed_mm_min(st)?)
        };
        match self.arc.take() {
            Some(arc) => self.push_arc(st, arc, motion, pose)?,
            None => self.blocks.push(motion, pose, None, st.line()),
        }
        self.moves += 1;
        Ok(())
    }

    /// `FEDRAT/`.
    fn fedrat(&mut self, st: &Statement) -> Result<(), ProgramError> {
        let f = feed(st, self.scale)?;
        if let Feed::PerRevolution(_) = f {
            self.notes.applied("FEDRAT/per revolution");
        }
        self.feed = Some(f);
        Ok(())
    }

    /// `MULTAX`, `MULTAX/ON`, `MULTAX/OFF`.
    fn multax_mode(&mut self, st: &Statement) -> Result<(), ProgramError> {
        self.multax = Some(match st.args.as_slice() {
            [] => true,
            [(_, w)] if w.eq_ignore_ascii_case("ON") => true,
            [(_, w)] if w.eq_ignore_ascii_case("OFF") => false,
            [(at, w), ..] => {
                return Err(st.error(*at, w, "MULTAX takes ON or OFF"));
            }
        });
        Ok(())
    }

    /// `UNITS/MM` or `UNITS/INCHES`.
    fn units(&mut self, st: &Statement) -> Result<(), ProgramError> {
        match st.args.as_slice() {
            [(_, w)] if w.eq_ignore_ascii_case("MM") => self.scale = 1.0,
            [(_, w)] if w.eq_ignore_ascii_case("INCHES") => self.scale = MM_PER_INCH,
            [(at, w), ..] => return Err(st.error(*at, w, "UNITS takes MM or INCHES")),
            [] => return Err(st.word_error("UNITS needs MM or INCHES")),
        }
        self.notes.applied("UNITS");
        Ok(())
    }

    /// `CIRCLE/xc,yc,zc,i,j,k,r[,…]`: the arc the next `GOTO` ends.
    fn circle(&mut self, st: &Statement) -> Result<(), ProgramError> {
        self.no_pending_arc()?;
        let v = numbers(st, &st.args)?;
        if !(7..=11).contains(&v.len()) {
            let message = format!(
                "takes the centre, the axis and the radius (7 values, then at most 4 more), got {}",
                v.len()
            );
            return Err(st.word_error(message));
        }
        let frame = self.mcs.after(&self.tracut);
        let centre = frame.point(Vector3::new(v[0], v[1], v[2]) * self.scale);
        let axis = frame.rotation * Vector3::new(v[3], v[4], v[5]);
        if axis.norm() < 1e-9 || v[6].is_nan() || v[6] <= 0.0 {
            return Err(st.word_error(
                "the axis (i, j, k) must not be zero and the radius must be positive",
            ));
        }
        self.arc = Some(PendingArc {
            centre,
            axis: axis.normalize(),
            radius: v[6] * self.scale,
            at: st.place(),
        });
        self.notes.applied("CIRCLE");
        Ok(())
    }

    /// `INTOL/t`, `OUTTOL/t`, `TOLER/t`: the chord tolerance of arcs and the path's tolerance.
    fn tolerance(&mut self, st: &Statement, which: Band) -> Result<(), ProgramError> {
        let v = numbers(st, &st.args)?;
        let [t] = v.as_slice() else {
            return Err(st.word_error("takes one tolerance value"));
        };
        if t.is_nan() || *t < 0.0 {
            return Err(st.word_error("a tolerance must not be negative"));
        }
        let t = t * self.scale;
        match which {
            Band::Inner => self.intol = t,
            Band::Outer => self.outtol = t,
            Band::Both => (self.intol, self.outtol) = (t, t),
        }
        // The band the CAM system kept the points in: the path may lie as far from them.
        let band = self.intol.max(self.outtol);
        self.notes.tolerance_mm = (band > 0.0).then_some(band);
        self.notes.applied(&st.name);
        Ok(())
    }

    /// `MCS/`, `MSYS/`, `TRACUT/`, each also `/NOMORE` (or `/OFF`) for the identity.
    fn coordinate_frame(&mut self, st: &Statement, which: FrameWord) -> Result<(), ProgramError> {
        let frame = if matches!(st.first_arg().as_str(), "NOMORE" | "OFF") && st.args.len() == 1 {
            Frame::IDENTITY
        } else {
            self.frame(st, which)?
        };
        if which == FrameWord::Tracut {
            self.tracut = frame;
        } else {
            self.mcs = frame;
        }
        self.notes.applied(&st.name);
        Ok(())
    }

    /// `TLDATA/`: the tool, unless `CUTTER/` gave it.
    fn tldata(&mut self, st: &Statement) -> Result<(), ProgramError> {
        let tool = tool_data(st, self.scale)?;
        if !self.cutter_given {
            self.tool = Some(tool);
        }
        self.notes.applied("TLDATA");
        Ok(())
    }

    /// `LOADTL/n`: the job's one tool; a change to another is refused.
    fn loadtl(&mut self, st: &Statement) -> Result<(), ProgramError> {
        let tool = match st.args.first().and_then(|(_, w)| number(w)) {
            Some(n) if n >= 0.0 && n.fract() == 0.0 && n <= u32::MAX as f64 => n as u32,
            _ => return Err(st.word_error("LOADTL takes the tool number first")),
        };
        match self.notes.tool_number {
            Some(loaded) if loaded != tool => {
                return Err(st.word_error(format!(
                    "a change from tool {loaded} to tool {tool}: a job optimises one tool's path; \
                     split the program at its tool changes"
                )))
            }
            _ => self.notes.tool_number = Some(tool),
        }
        self.notes.ignored("LOADTL");
        Ok(())
    }

    /// A word accepted only as `/OFF` (`CUTCOM`, `CYCLE`), listed as `WORD/OFF`; else refused.
    fn off_only(&mut self, st: &Statement, why: &str) -> Result<(), ProgramError> {
        if st.first_arg() == "OFF" {
            self.notes.ignored(&format!("{}/OFF", st.name));
            Ok(())
        } else {
            Err(st.word_error(why))
        }
    }
}

fn arc_without_end(arc: PendingArc) -> ProgramError {
    ProgramError::new(
        arc.at.0,
        arc.at.1,
        "CIRCLE",
        "a CIRCLE/ needs the GOTO/ of its end point next",
    )
}

impl Reader {
    /// The pose of a `GOTO`/`FROM` with 3 or 6 values.
    fn pose(&mut self, st: &Statement, v: &[f64]) -> Result<[f64; 6], ProgramError> {
        let s = self.scale;
        match v.len() {
            3 => {}
            6 => {
                if self.multax == Some(false) {
                    return Err(st.word_error(
                        "a tool axis (6 values) needs MULTAX; MULTAX/OFF is in effect",
                    ));
                }
                let norm = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5]).sqrt();
                if norm < 1e-9 {
                    return Err(st.word_error("the tool axis (i, j, k) must not be zero"));
                }
                self.axis = [v[3], v[4], v[5]];
            }
            n => {
                let message = format!("takes 3 values (x, y, z) or 6 (x, y, z, i, j, k), got {n}");
                return Err(st.word_error(message));
            }
        }
        let [i, j, k] = self.axis;
        Ok([v[0] * s, v[1] * s, v[2] * s, i, j, k])
    }

    /// `SPINDL/RPM,n`, `SPINDL/n[,RPM]`, `/OFF`, `/ON`; a surface speed (`SFM`, `SMM`) leaves the
    /// speed unknown. Only feeds per revolution use it.
    fn spindle(&mut self, args: &[(usize, &str)]) {
        let words: Vec<String> = args.iter().map(|(_, w)| w.to_ascii_uppercase()).collect();
        if words.iter().any(|w| w == "OFF") {
            self.rpm = None;
        } else if words.iter().any(|w| w == "SFM" || w == "SMM") {
            self.rpm = None;
            self.last_rpm = None;
        } else if let Some(n) = spindle_speed(&words) {
            self.rpm = Some(n);
            self.last_rpm = Some(n);
        } else if words.iter().any(|w| w == "ON") {
            self.rpm = self.last_rpm;
        }
    }

    /// The feed of a cutting move, mm/min.
    fn feed_mm_min(&self, st: &Statement) -> Result<f64, ProgramError> {
        match self.feed {
            None => {
                Err(st.word_error("a cutting GOTO needs a feed: give FEDRAT/ first (or RAPID)"))
            }
            Some(Feed::PerMinute(f)) => Ok(f),
            Some(Feed::PerRevolution(f)) => self.rpm.map(|n| f * n).ok_or_else(|| {
                st.word_error(
                    "a feed per revolution needs the spindle speed: give SPINDL/RPM,n first",
                )
            }),
        }
    }

    /// The frame of `MCS/` (12 values), `MSYS/` (9) or `TRACUT/` (12).
    fn frame(&self, st: &Statement, which: FrameWord) -> Result<Frame, ProgramError> {
        let v = numbers(st, &st.args)?;
        let s = self.scale;
        let frame = match (which, v.len()) {
            (FrameWord::Msys, 9) => {
                let mut a: [f64; 9] = v.try_into().expect("9 values");
                a[..3].iter_mut().for_each(|x| *x *= s);
                Frame::from_origin_and_xy(&a)
            }
            (FrameWord::Mcs, 12) => {
                let mut a: [f64; 12] = v.try_into().expect("12 values");
                a[9..].iter_mut().for_each(|x| *x *= s);
                Frame::from_axes_and_origin(&a)
            }
            (FrameWord::Tracut, 12) => {
                let mut a: [f64; 12] = v.try_into().expect("12 values");
                for i in [3, 7, 11] {
                    a[i] *= s;
                }
                Frame::from_rows(&a)
            }
            (_, n) => {
                let want = if which == FrameWord::Msys { 9 } else { 12 };
                let message = format!("takes {want} values (or NOMORE), got {n}");
                return Err(st.word_error(message));
            }
        };
        frame.map_err(|m| st.word_error(m))
    }

    /// `DELAY/t` (s) or `DELAY/REV,n` (spindle revolutions): the dwell, s.
    fn delay(&self, st: &Statement) -> Result<f64, ProgramError> {
        let seconds = match st.args.as_slice() {
            [(at, w)] => number(w).ok_or_else(|| st.error(*at, w, "expected the dwell in s"))?,
            [(at, unit), (vat, v)] if unit.eq_ignore_ascii_case("REV") => {
                let n = number(v).ok_or_else(|| st.error(*vat, v, "expected a number"))?;
                let rpm = self.rpm.ok_or_else(|| {
                    st.error(*at, unit, "a dwell in revolutions needs the spindle speed")
                })?;
                60.0 * n / rpm
            }
            _ => {
                return Err(
                    st.word_error("takes the dwell in s, or REV and a number of revolutions")
                )
            }
        };
        if !(seconds > 0.0 && seconds <= MAX_DWELL_S) {
            let message = format!("a dwell lasts more than 0 and at most {MAX_DWELL_S} s");
            return Err(st.word_error(message));
        }
        Ok(seconds)
    }

    /// The chords of the arc from the last pose to `end`, the tool axis interpolated along it.
    fn push_arc(
        &mut self,
        st: &Statement,
        arc: PendingArc,
        motion: Motion,
        end: [f64; 6],
    ) -> Result<(), ProgramError> {
        let start = *self
            .blocks
            .last_pose()
            .ok_or_else(|| st.word_error("an arc needs a start: a move before CIRCLE/"))?;
        let v = |p: &[f64; 6], o: usize| Vector3::new(p[o], p[o + 1], p[o + 2]);
        let given = [self.intol, self.outtol]
            .into_iter()
            .filter(|t| *t > 0.0)
            .fold(f64::INFINITY, f64::min);
        let tolerance = if given.is_finite() {
            given.max(MIN_TOLERANCE_MM)
        } else {
            DEFAULT_TOLERANCE_MM
        };
        let circle = Arc {
            start: v(&start, 0),
            end: v(&end, 0),
            centre: arc.centre,
            axis: arc.axis,
            clockwise: false,
        };
        let mismatch = (circle.radius() - arc.radius).abs();
        if mismatch > RADIUS_MISMATCH_MM && mismatch > RADIUS_MISMATCH_RELATIVE * arc.radius {
            return Err(ProgramError::new(
                arc.at.0,
                arc.at.1,
                "CIRCLE",
                format!(
                    "the radius {} mm differs from the distance {:.6} mm of the start to the axis",
                    arc.radius,
                    circle.radius()
                ),
            ));
        }
        let chords = circle.chords(tolerance).map_err(|e| {
            let line = st.line();
            ProgramError::new(
                arc.at.0,
                arc.at.1,
                "CIRCLE",
                format!("{e} (end: line {line})"),
            )
        })?;
        let (u0, u1) = (v(&start, 3).normalize(), v(&end, 3).normalize());
        let count = chords.len();
        for (i, p) in chords.into_iter().enumerate() {
            let pose = if i + 1 == count {
                end
            } else {
                let f = (i + 1) as f64 / count as f64;
                let u = (u0 * (1.0 - f) + u1 * f).normalize();
                [p.x, p.y, p.z, u.x, u.y, u.z]
            };
            self.blocks.push(motion, pose, None, st.line());
        }
        Ok(())
    }
}
