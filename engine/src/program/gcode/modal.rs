//! The modal state of the G-code reader ([`Reader`]) and how it applies a line: its M codes,
//! its tool, its G codes (one arm per kind of [`G`] and of [`M`]), then its dwell or its move,
//! then its stops. Every move becomes machine axes: as written without TCP, through the IKT of
//! its tool-tip pose with TCP (docs/model.md §5), the rotary words choosing the branch.

use super::lexer::value_text;
use super::statement::{Code, FeedMode, Line, Mode, Note, Tcp, G, M};
use crate::kinematics::{fkt_joints, ikt, Joints, Pose};
use crate::plan::{move_length, StopCause, MAX_DWELL_S};
use crate::profile::MachineProfile;
use crate::program::arc::{Arc, DEFAULT_TOLERANCE_MM};
use crate::program::{
    degrees, AxisPosition, Blocks, Motion, Notes, Program, ProgramError, ReadOptions, StartTaken,
    Word, STOP_REST_S,
};
use nalgebra::Vector3;

/// The modal state of the reader.
pub(super) struct Reader<'o> {
    options: &'o ReadOptions,
    table: f64,
    incremental: bool,
    scale: f64,
    mode: Option<Mode>,
    feed_mode: FeedMode,
    /// The last `F`, as written (scaled to mm for per-minute and per-revolution feeds).
    feed: Option<f64>,
    /// Spindle speed, rev/min.
    rpm: Option<f64>,
    plane: [usize; 3],
    arc_centre_absolute: bool,
    tcp: Option<Tcp>,
    /// The work offset in effect: its code and `[X, Y, Z, A, C]` (mm, rad).
    offset: Option<(String, Joints)>,
    exact_stop: bool,
    /// Machine position, once every axis is known.
    machine: Option<Joints>,
    /// The program's coordinates of that position in the current mode and offset: `X Y Z` and
    /// `A C` (mm, rad), and with `G43.5` the tool axis `I J K`.
    program: Option<Joints>,
    vector: Vector3<f64>,
    /// The tool `T` selected and the one loaded by `M6`.
    selected_tool: Option<(u32, usize)>,
    loaded_tool: Option<u32>,
    /// The line that ended the program (`M2`, `M30`), after which no word may follow.
    ended: Option<usize>,
    pub(super) notes: Notes,
    blocks: Blocks,
}

/// What a line's M and G codes ask of the line beyond the modal state.
#[derive(Default)]
struct Effects<'a> {
    /// `G4`: the line is a dwell.
    dwell: Option<Word<'a>>,
    /// The rest after the line's move.
    stop: Option<StopCause>,
    /// `M2`, `M30`: the line ends the program.
    ends: bool,
    /// `M6`: the tool change.
    tool_change: Option<Word<'a>>,
    /// `G64`: `P` is the blending tolerance.
    blending: bool,
    /// TCP or the work offset changed the meaning of the coordinates.
    frame_changed: bool,
}

impl<'o> Reader<'o> {
    pub(super) fn new(profile: &MachineProfile, options: &'o ReadOptions) -> Self {
        Reader {
            options,
            table: profile.table_height_mm,
            incremental: false,
            scale: 1.0,
            mode: None,
            feed_mode: FeedMode::PerMinute,
            feed: None,
            rpm: None,
            plane: [0, 1, 2],
            arc_centre_absolute: false,
            tcp: None,
            offset: None,
            exact_stop: false,
            machine: None,
            program: None,
            vector: Vector3::z(),
            selected_tool: None,
            loaded_tool: None,
            ended: None,
            notes: Notes::default(),
            blocks: Blocks::new(profile),
        }
    }
}

impl Reader<'_> {
    /// Applies one line; a line after the end of the program is refused.
    pub(super) fn apply(&mut self, line: &Line) -> Result<(), ProgramError> {
        if let Some(end) = self.ended {
            return Err(line.error(
                &line.first,
                &format!("word after the end of the program (line {end})"),
            ));
        }
        if self.line(line)? {
            self.ended = Some(line.n);
        }
        Ok(())
    }

    /// The program read, with the tool it loads.
    pub(super) fn finish(mut self) -> Program {
        self.notes.tool_number = self.loaded_tool;
        Program {
            toolpath: self.blocks.finish(),
            tool: None,
            notes: self.notes,
        }
    }

    /// Applies one line: its modal codes, then its move, then its stops. `true` when the line
    /// ends the program.
    fn line(&mut self, line: &Line) -> Result<bool, ProgramError> {
        let mut fx = Effects::default();
        for code in &line.m {
            self.apply_m(line, code, &mut fx)?;
        }
        self.select_tool(line)?;
        if let Some(w) = fx.tool_change {
            self.change_tool(line, &w)?;
        }
        for code in &line.g {
            self.apply_g(line, code, &mut fx)?;
        }
        if fx.frame_changed {
            // The same machine position in the new coordinates.
            self.program = self.machine.map(|q| self.program_of(&q));
        }
        if let Some((f, _)) = line.f {
            self.feed = Some(match self.feed_mode {
                FeedMode::InverseTime => f,
                _ => f * self.scale,
            });
        }
        if let Some(s) = line.s {
            self.rpm = (s > 0.0).then_some(s);
        }
        let first_axis = line.first_axis();
        // P: a dwell's seconds, or the blending tolerance of G64.
        if let Some(g4) = fx.dwell {
            self.dwell(line, &g4, first_axis)?;
            return Ok(fx.ends);
        }
        self.blending_tolerance(line, fx.blending)?;
        match first_axis {
            Some(first_axis) => self.move_line(line, &first_axis, fx.stop)?,
            None => self.no_move(line, fx.stop)?,
        }
        Ok(fx.ends)
    }

    /// One M code: a TCP word of the job, else its entry of `M_CODES`.
    fn apply_m<'a>(
        &mut self,
        line: &Line,
        code: &Code<'a, M>,
        fx: &mut Effects<'a>,
    ) -> Result<(), ProgramError> {
        let word = &code.name;
        if self
            .options
            .tcp_on
            .iter()
            .any(|t| t.eq_ignore_ascii_case(word))
        {
            fx.frame_changed |= self.set_tcp(Some(Tcp::RotaryWords));
            self.notes.applied(&format!("{word} (TCP on)"));
            return Ok(());
        }
        if self
            .options
            .tcp_off
            .iter()
            .any(|t| t.eq_ignore_ascii_case(word))
        {
            fx.frame_changed |= self.set_tcp(None);
            self.notes.applied(&format!("{word} (TCP off)"));
            return Ok(());
        }
        let Some(m) = code.entry else {
            return Err(line.error(&code.word, "unsupported M code"));
        };
        match m {
            M::Stop => {
                fx.stop = Some(StopCause::ProgramStop);
                self.notes.applied("M0");
            }
            M::OptionalStop => {
                fx.stop.get_or_insert(StopCause::OptionalStop);
                self.notes.applied("M1");
            }
            M::End => {
                fx.ends = true;
                self.notes.ignored(word);
            }
            M::ToolChange => fx.tool_change = Some(code.word),
            M::Ignored => self.notes.ignored(word),
            M::Refused(why) => return Err(line.error(&code.word, why)),
        }
        Ok(())
    }

    /// One G code: its entry of `G_CODES`, applied, then listed as the entry says.
    fn apply_g<'a>(
        &mut self,
        line: &Line,
        code: &Code<'a, (G, Note)>,
        fx: &mut Effects<'a>,
    ) -> Result<(), ProgramError> {
        let Some((g, note)) = code.entry else {
            return Err(line.error(&code.word, "unsupported G code"));
        };
        let name = &code.name;
        match g {
            G::Motion(mode) => self.mode = Some(mode),
            G::Dwell => fx.dwell = Some(code.word),
            G::Plane(p) => self.plane = p,
            G::Incremental(on) => self.incremental = on,
            G::Units(scale) => self.scale = scale,
            G::Feed(mode) => self.feed_mode = mode,
            G::ArcCentreAbsolute(on) => self.arc_centre_absolute = on,
            G::TcpOn(kind) => fx.frame_changed |= self.set_tcp(Some(kind)),
            G::TcpOff => fx.frame_changed |= self.set_tcp(None),
            G::WorkOffset => {
                let offset = self.options.work_offset(name);
                self.notes.work_offsets.insert(name.clone(), offset);
                self.offset = Some((name.clone(), offset.joints()));
                fx.frame_changed = true;
            }
            G::ExactStopMode(on) => {
                self.exact_stop = on;
                if !on {
                    fx.blending = true;
                }
            }
            G::ExactStopHere => {
                fx.stop.get_or_insert(StopCause::ExactStop);
            }
            G::Ignored => {}
            G::Refused(why) => return Err(line.error(&code.word, why)),
        }
        match note {
            Note::Applied => self.notes.applied(name),
            Note::Ignored => self.notes.ignored(name),
            Note::Unlisted => {}
        }
        Ok(())
    }

    /// `T n`: selects the tool `M6` loads.
    fn select_tool(&mut self, line: &Line) -> Result<(), ProgramError> {
        if let Some((t, w)) = line.t {
            if t < 0.0 || t.fract() != 0.0 || t > u32::MAX as f64 {
                return Err(line.error(&w, "a tool number is a whole number ≥ 0"));
            }
            self.selected_tool = Some((t as u32, line.n));
            self.notes.ignored("T");
        }
        Ok(())
    }

    /// `G4 P`: a dwell of `P` s after the last move, on a line that does not move.
    fn dwell(
        &mut self,
        line: &Line,
        g4: &Word,
        first_axis: Option<Word>,
    ) -> Result<(), ProgramError> {
        if let Some(w) = first_axis {
            return Err(line.error(&w, "a dwell (G4) line must not move"));
        }
        let (seconds, pw) = line
            .p
            .ok_or_else(|| line.error(g4, "G4 needs the dwell as P, in s"))?;
        if !(seconds > 0.0 && seconds <= MAX_DWELL_S) {
            return Err(line.error(
                &pw,
                &format!("a dwell lasts more than 0 and at most {MAX_DWELL_S} s"),
            ));
        }
        if !self.blocks.dwell(seconds) {
            self.notes.ignored("G4 (before the first move)");
        }
        Ok(())
    }

    /// `P` on a line that is not a dwell: the blending tolerance of `G64` (`blending`), else
    /// refused.
    fn blending_tolerance(&mut self, line: &Line, blending: bool) -> Result<(), ProgramError> {
        if let Some((p, w)) = line.p {
            if !blending {
                return Err(line.error(
                    &w,
                    "P is only read as the dwell of G4 or the tolerance of G64",
                ));
            }
            if !(p >= 0.0 && p.is_finite()) {
                return Err(line.error(&w, "a blending tolerance must not be negative"));
            }
            // `G64 P0` asks for no tolerance bound: the job's tolerance applies.
            if p > 0.0 {
                self.notes.tolerance_mm = Some(p * self.scale);
            }
        }
        Ok(())
    }

    /// A line without a move: a tool axis, an arc centre or a radius is an error; its stop
    /// rests where the machine stands.
    fn no_move(&mut self, line: &Line, stop: Option<StopCause>) -> Result<(), ProgramError> {
        if self.vector_given(line) {
            return Err(line.error(&line.first, "a tool axis (I, J, K) without a move"));
        }
        if line.ijk.iter().any(Option::is_some) || line.r.is_some() {
            return Err(line.error(&line.first, "an arc centre or radius without an end point"));
        }
        if let Some(cause) = stop {
            self.rest_after_move(cause);
        }
        Ok(())
    }

    /// A line's move in the modal motion, then the rest its stop or exact stop asks for.
    fn move_line(
        &mut self,
        line: &Line,
        first_axis: &Word,
        stop: Option<StopCause>,
    ) -> Result<(), ProgramError> {
        let Some(mode) = self.mode else {
            return Err(line.error(
                first_axis,
                "a move needs a motion mode: G0, G1, G2 or G3 first",
            ));
        };
        let from = self.machine;
        let path = self.move_path(line, mode, first_axis)?;
        let motion = match mode {
            Mode::Rapid => Motion::Rapid,
            _ => Motion::Feed(
                self.feed_mm_min(from, &path, line.f.map(|(_, w)| w))
                    .map_err(|m| line.error(&line.f.map_or(*first_axis, |(_, w)| w), &m))?,
            ),
        };
        for q in &path {
            let Pose { cl, u } = fkt_joints(self.table, q);
            self.blocks
                .push(motion, [cl.x, cl.y, cl.z, u.x, u.y, u.z], Some(*q), line.n);
        }
        let cause = stop.or(self.exact_stop.then_some(StopCause::ExactStop));
        if let Some(cause) = cause {
            self.rest_after_move(cause);
        }
        Ok(())
    }

    /// The rest a stop word asks for after the line's move (or where the machine stands).
    fn rest_after_move(&mut self, cause: StopCause) {
        let seconds = if cause == StopCause::ProgramStop {
            STOP_REST_S
        } else {
            0.0
        };
        if !self.blocks.rest(cause, seconds) {
            let name = match cause {
                StopCause::ProgramStop => "M0",
                StopCause::OptionalStop => "M1",
                _ => "G9",
            };
            self.notes
                .ignored(&format!("{name} (before the first move)"));
        }
    }

    /// `M6`: loads the selected tool; the job has one tool, so a change to another is refused.
    fn change_tool(&mut self, line: &Line, w: &Word) -> Result<(), ProgramError> {
        let Some((tool, _)) = self.selected_tool else {
            return Err(line.error(w, "M6 needs a tool selected with T first"));
        };
        match self.loaded_tool {
            Some(loaded) if loaded != tool => {
                return Err(line.error(
                    w,
                    &format!(
                        "a change from tool {loaded} to tool {tool}: a job optimises one tool's \
                         path; split the program at its tool changes"
                    ),
                ))
            }
            _ => self.loaded_tool = Some(tool),
        }
        self.notes.ignored("M6");
        Ok(())
    }

    /// Switches TCP; `true` when the meaning of the coordinates changed.
    fn set_tcp(&mut self, tcp: Option<Tcp>) -> bool {
        if tcp == Some(Tcp::Vector) {
            // The tool axis `I J K` left out is the machine's current one.
            if let Some(q) = &self.machine {
                self.vector = fkt_joints(self.table, q).u;
            }
        }
        std::mem::replace(&mut self.tcp, tcp) != tcp
    }

    fn vector_given(&self, line: &Line) -> bool {
        self.tcp == Some(Tcp::Vector)
            && matches!(self.mode, Some(Mode::Linear | Mode::Rapid))
            && line.ijk.iter().any(Option::is_some)
    }

    fn offset(&self) -> Joints {
        self.offset.as_ref().map_or([0.0; 5], |(_, o)| *o)
    }

    /// The program's coordinates of a machine position in the current mode and offset.
    fn program_of(&self, q: &Joints) -> Joints {
        let o = self.offset();
        match self.tcp {
            None => std::array::from_fn(|i| q[i] - o[i]),
            Some(_) => {
                let cl = fkt_joints(self.table, q).cl;
                [
                    cl.x - o[0],
                    cl.y - o[1],
                    cl.z - o[2],
                    q[3] - o[3],
                    q[4] - o[4],
                ]
            }
        }
    }

    /// The machine position of program coordinates `p` (and, with `G43.5`, the tool axis),
    /// continuous with `previous` where the IKT has two branches.
    fn machine_of(&self, p: &Joints, previous: Option<&Joints>) -> Joints {
        let o = self.offset();
        match self.tcp {
            None => std::array::from_fn(|i| p[i] + o[i]),
            Some(kind) => {
                let cl = Vector3::new(p[0] + o[0], p[1] + o[1], p[2] + o[2]);
                let (u, hint) = match kind {
                    Tcp::RotaryWords => {
                        let (a, c) = (p[3] + o[3], p[4] + o[4]);
                        let u = Vector3::new(c.sin() * a.sin(), c.cos() * a.sin(), a.cos());
                        (u, (a, c))
                    }
                    Tcp::Vector => {
                        let hint = previous.map_or((0.0, 0.0), |q| (q[3], q[4]));
                        (self.vector, hint)
                    }
                };
                ikt(self.table, &Pose { cl, u }, hint)
            }
        }
    }

    /// The machine positions of a move after its start: one, or an arc's chords.
    fn move_path(
        &mut self,
        line: &Line,
        mode: Mode,
        first_axis: &Word,
    ) -> Result<Vec<Joints>, ProgramError> {
        let err = |m: &str| line.error(first_axis, m);
        let start_program = match self.program {
            Some(p) => p,
            None => self.first_start(line, mode, first_axis)?,
        };
        let mut target = start_program;
        for (i, a) in line.axes.iter().enumerate() {
            if let Some((v, w)) = a {
                let v = if i < 3 {
                    v * self.scale
                } else {
                    degrees::radians_of(value_text(w)).unwrap_or(v.to_radians())
                };
                target[i] = if self.incremental && self.program.is_some() {
                    target[i] + v
                } else {
                    v
                };
            }
        }
        let arc = matches!(mode, Mode::Arc { .. });
        if self.tcp == Some(Tcp::Vector) && !arc {
            if let Some(v) = self.tool_vector(line)? {
                self.vector = v;
            }
        }
        let from = self.machine;
        let path: Vec<Joints> = match (mode, from) {
            (Mode::Arc { clockwise }, Some(_)) => {
                if target[3] != start_program[3] || target[4] != start_program[4] {
                    return Err(err(
                        "an arc must not move A or C (post five-axis arcs as G1 moves)",
                    ));
                }
                let chords = self
                    .arc(start_program, target, clockwise, line)
                    .map_err(|m| err(&m))?;
                let mut previous = from;
                chords
                    .into_iter()
                    .map(|p| {
                        let q = self.machine_of(&p, previous.as_ref());
                        previous = Some(q);
                        q
                    })
                    .collect()
            }
            _ => {
                if line.ijk.iter().any(Option::is_some) && self.tcp != Some(Tcp::Vector)
                    || line.r.is_some()
                {
                    return Err(err("I, J, K and R belong to arcs (G2, G3)"));
                }
                vec![self.machine_of(&target, from.as_ref())]
            }
        };
        self.program = Some(target);
        self.machine = path.last().copied();
        Ok(path)
    }

    /// The program coordinates a first move starts from: the job's start position, the axes
    /// the move leaves out listed in the notes.
    fn first_start(
        &mut self,
        line: &Line,
        mode: Mode,
        first_axis: &Word,
    ) -> Result<Joints, ProgramError> {
        let err = |m: &str| line.error(first_axis, m);
        if self.incremental {
            return Err(err("the first move must be absolute (G90)"));
        }
        if matches!(mode, Mode::Arc { .. }) {
            return Err(err("the first move cannot be an arc"));
        }
        // Axes the first move leaves out start where the machine stands.
        let start = self.options.start;
        let missing: Vec<String> = (0..5)
            .filter(|&i| line.axes[i].is_none())
            .map(|i| ["x", "y", "z", "a", "c"][i].to_string())
            .collect();
        if !missing.is_empty() {
            self.notes.start = Some(StartTaken {
                position: AxisPosition::of_joints(&start),
                axes: missing,
            });
        }
        self.vector = fkt_joints(self.table, &start).u;
        Ok(self.program_of(&start))
    }

    /// `G43.5`'s tool axis `I J K` of a line, normalised; `None` when the line gives none.
    fn tool_vector(&self, line: &Line) -> Result<Option<Vector3<f64>>, ProgramError> {
        if line.ijk.iter().all(Option::is_none) {
            return Ok(None);
        }
        let mut v = self.vector;
        for (i, c) in line.ijk.iter().enumerate() {
            if let Some((x, _)) = c {
                v[i] = *x;
            }
        }
        let norm = v.norm();
        if norm.is_nan() || norm <= 1e-9 {
            let w = line.ijk.iter().flatten().next().expect("given").1;
            return Err(line.error(&w, "the tool axis (I, J, K) must not be zero"));
        }
        Ok(Some(v / norm))
    }

    /// The chords of an arc from `start` to `end` in the program's linear coordinates, the
    /// rotary ones held.
    fn arc(
        &self,
        start: Joints,
        end: Joints,
        clockwise: bool,
        line: &Line,
    ) -> Result<Vec<Joints>, String> {
        let p = |q: &Joints| Vector3::new(q[0], q[1], q[2]);
        let (p0, p1) = (p(&start), p(&end));
        let [u, v, w] = self.plane;
        let mut normal = Vector3::zeros();
        normal[w] = 1.0;
        let offsets: [Option<f64>; 3] = line.ijk.map(|c| c.map(|(x, _)| x * self.scale));
        let centre = match line.r {
            Some((r, _)) => {
                if offsets.iter().any(Option::is_some) {
                    return Err("an arc takes a centre (I, J, K) or a radius (R), not both".into());
                }
                centre_of_radius(p0, p1, r * self.scale, [u, v], clockwise)?
            }
            None => {
                if offsets[w].is_some() {
                    return Err(format!("{} is not in the arc's plane", ['I', 'J', 'K'][w]));
                }
                let mut c = p0;
                for i in [u, v] {
                    let o = offsets[i].ok_or_else(|| {
                        format!(
                            "an arc in this plane needs {} and {} (or R)",
                            ['I', 'J', 'K'][u],
                            ['I', 'J', 'K'][v]
                        )
                    })?;
                    c[i] = if self.arc_centre_absolute {
                        o
                    } else {
                        p0[i] + o
                    };
                }
                c
            }
        };
        let chords = Arc {
            start: p0,
            end: p1,
            centre,
            axis: normal,
            clockwise,
        }
        .chords(DEFAULT_TOLERANCE_MM)
        .map_err(|e| e.to_string())?;
        Ok(chords
            .into_iter()
            .map(|c| [c.x, c.y, c.z, start[3], start[4]])
            .collect())
    }

    /// The tool-tip feed of a feed move along `path` from `from`, mm/min.
    fn feed_mm_min(
        &mut self,
        from: Option<Joints>,
        path: &[Joints],
        f_word: Option<Word>,
    ) -> Result<f64, String> {
        match self.feed_mode {
            FeedMode::PerMinute => self
                .feed
                .ok_or_else(|| "a feed move needs a feed: give F first".into()),
            FeedMode::PerRevolution => {
                let f = self.feed.ok_or("a feed move needs a feed: give F first")?;
                let rpm = self
                    .rpm
                    .ok_or("a feed per revolution (G95) needs S first")?;
                Ok(f * rpm)
            }
            FeedMode::InverseTime => {
                if f_word.is_none() {
                    return Err("in inverse time (G93) every feed move needs its own F".into());
                }
                let per_min = self.feed.expect("F read");
                // The move's length as the planner measures it (tool tip, or degrees of a
                // rotary-only move), so that it runs in 1/F min.
                let mut length = 0.0;
                let mut last = from;
                for q in path {
                    if let Some(l) = last {
                        length += move_length(self.table, &l, q);
                    }
                    last = Some(*q);
                }
                if length < 1e-9 {
                    return Err("an inverse-time move must move the tool".into());
                }
                Ok(length * per_min)
            }
        }
    }
}

/// The centre of the arc of radius `|r|` from `p0` to `p1` in the plane of axes `[u, v]`: the
/// shorter arc for `r > 0`, the longer for `r < 0` (ISO), on the side the direction asks.
fn centre_of_radius(
    p0: Vector3<f64>,
    p1: Vector3<f64>,
    r: f64,
    [u, v]: [usize; 2],
    clockwise: bool,
) -> Result<Vector3<f64>, String> {
    let (du, dv) = (p1[u] - p0[u], p1[v] - p0[v]);
    let d = (du * du + dv * dv).sqrt();
    if d < 1e-9 {
        return Err("an arc by radius (R) cannot be a full circle: give I, J, K".into());
    }
    let half = d / 2.0;
    let h2 = r * r - half * half;
    if h2 < -(1e-6 * r * r).max(1e-8) {
        return Err(format!(
            "the radius {} is less than half the chord {half}",
            r.abs()
        ));
    }
    let h = h2.max(0.0).sqrt();
    // The centre lies to the left of the chord (looking from p0 to p1) for a counter-clockwise
    // arc shorter than a half turn, to the right for a clockwise one; R < 0 swaps the sides.
    let left = !clockwise ^ (r < 0.0);
    let sign = if left { 1.0 } else { -1.0 };
    let mut c = (p0 + p1) / 2.0;
    c[u] += -dv / d * h * sign;
    c[v] += du / d * h * sign;
    Ok(c)
}
