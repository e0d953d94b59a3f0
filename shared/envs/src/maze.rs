//! The large maze: a point mass drives through a 13 x 14 grid of unit wall cells from its start in
//! cell (11, 4) to the goal (8.5, 12) in cell (9, 12), 32 cells of corridor away (HUGE, Appendix
//! C; the authors' `complex_maze_env.py`, maze type 3, `HARD_MAZE3`: the one whose target is
//! (8.5, 12)).
//!
//! The original is a MuJoCo point mass (a sphere of radius 0.1 and density 1000, so a mass of
//! 4.19) on two slide joints with damping 1, pushed by one motor per axis of gear 100, stepped
//! 4 x 0.01 s per action with MuJoCo's Euler integrator (implicit in the damping), its velocity
//! clipped to +-5 before each action. Unlike four rooms this agent has momentum that lasts for
//! seconds, so the velocity is part of the observation. It is integrated the same way here; the
//! walls are the map's cells, boxes the agent's disc slides along without friction (`condim=1`),
//! losing the velocity into the wall (an inelastic contact). The motion is cut into pieces
//! shorter than half the agent's radius, so the agent never tunnels through a wall.
//!
//! Coordinates are the original's: `x` runs down the rows of the map text and `y` along a row
//! (the original's `maze_arr[x][y]`), and cell `(i, j)` covers
//! `[origin + i * cell_size, origin + (i + 1) * cell_size)` in `x` (likewise `j` in `y`), with the
//! original's origin -0.7 (its wall boxes sit at `(i + 1, j + 1)` while its agent's body sits at
//! 1.2). Renders put `+x` to the right and `+y` up, as the original's plots do, so the picture
//! is the map text turned a quarter turn counter-clockwise and mirrored.
//!
//! The oracle ([`MazeOracle::Path`], the default) is the shortest corridor distance in cells: the
//! breadth-first-search cell count between the agent's and the goal's cells (all pairs computed
//! once), refined by where the two points sit in their cells; at cell centres it equals the cell
//! count, which is what the original's hand-written per-cell table holds (within its hand
//! edits, see [`MazeOracle`]).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::geometry::{distance, Vec2};
use crate::render::{canvas_to_rgb64, fill_circle, fill_rects, white_canvas, WorldView};
use crate::validate::{finite, non_negative, positive};
use crate::{planar_direction, Action, ActionSpace, Env, EnvSpec, Rgb64};

/// Colours of the render: dark grey walls, a blue agent, a green goal.
pub const WALL_RGB: [u8; 3] = [64, 64, 64];
pub const AGENT_RGB: [u8; 3] = [30, 90, 230];
pub const GOAL_RGB: [u8; 3] = [20, 170, 60];

/// Drawn radii in cells. The agent's true radius (0.1) would be half a pixel.
pub const AGENT_DRAW_RADIUS: f32 = 0.35;
pub const GOAL_DRAW_RADIUS: f32 = 0.45;

/// The original's four actions, in its order: `+x`, `+y`, `-x`, `-y` (no no-op).
pub const FOUR_ACTIONS: [[f32; 2]; 4] = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]];

/// Largest map the oracle's all-pairs table is built for (cells, walls included).
pub const MAX_MAP_CELLS: usize = 64 * 64;

/// Cell-count distances between free cells: this marks a pair with no path.
const UNREACHABLE: u16 = u16::MAX;
/// No neighbour in that direction (a wall or the edge of the map).
const NO_CELL: u32 = u32::MAX;
/// Contacts resolved per motion piece; a disc in a corner touches two walls.
const MAX_PUSH_PASSES: usize = 4;
/// Penetration below this (in world units) is accepted, against rounding.
const CONTACT_SLOP: f32 = 1e-6;

/// The paper's maze (the original's `HARD_MAZE3`, `X`/`#` as `#`, `O`/`0` as `.`).
pub const PAPER_MAP: [&str; 13] = [
    "##############",
    "#..#....#..#.#",
    "##.#.##...##.#",
    "##.#.##.###..#",
    "#.....#.#....#",
    "#.###.#.#.####",
    "#....##......#",
    "#.##.#######.#",
    "#..#.#.#####.#",
    "#..#.#......G#",
    "#..#.#.#.##.##",
    "###.S#.#.##..#",
    "##############",
];

/// Which discrete actions the agent has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MazeActions {
    /// The original code's four pushes `+x`, `+y`, `-x`, `-y` ([`FOUR_ACTIONS`]).
    Four,
    /// The paper's text (Appendix C says "discrete with dimension 9, as in four rooms"): the
    /// 3 x 3 grid of [`grid_action_2d`](crate::grid_action_2d), diagonals and the no-op included.
    Nine,
}

/// How the oracle measures the distance to a goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MazeOracle {
    /// Continuous corridor distance in cells (see [`Maze::path_distance`]).
    Path,
    /// The original's rule: the straight distance (in cells) inside the goal's cell, else the
    /// whole number of cells between the two cells. The original read that number from a
    /// hand-written table, which inflates dead-end branches (its (10, 6) holds 30 where the
    /// corridor is 7 cells) and is off by one on part of the main path; this uses the true
    /// breadth-first-search count. Its success region is the goal's cell and the free cells next
    /// to it.
    Cells,
}

/// Everything that defines the maze task. Missing fields take the paper's values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MazeParams {
    /// The layout, one string per row of cells (row `i` holds the cells at `x` index `i`):
    /// `#` a wall, `.` free, `S` the free start cell and `G` the free goal cell (each optional,
    /// at most one; when given, `start` / `goal` must lie in it). Outside the map is wall.
    pub map: Vec<String>,
    /// Side of a cell in world units.
    pub cell_size: f32,
    /// World position of the lower corner of cell (0, 0).
    pub origin: [f32; 2],
    /// The agent's start (the original: its `S` tile's indices).
    pub start: [f32; 2],
    /// Half-width of a uniform box of start offsets (0: deterministic start, as the original).
    pub start_noise: f32,
    /// The target (the original: its `G` tile's indices minus (0.5, 0)).
    pub goal: [f32; 2],
    pub agent_radius: f32,
    /// The agent's mass; force is `motor_gear * action` per axis, damping force `-damping * v`.
    pub agent_mass: f32,
    pub motor_gear: f32,
    pub damping: f32,
    /// Each velocity component is clipped to `+-max_speed` before every action.
    pub max_speed: f32,
    /// Integration step in seconds.
    pub dt: f32,
    /// Integration steps per action.
    pub frame_skip: usize,
    pub actions: MazeActions,
    pub oracle: MazeOracle,
    /// Success when the oracle distance to the goal is at most this (in cells).
    pub success_threshold: f32,
}

impl Default for MazeParams {
    fn default() -> Self {
        MazeParams {
            map: PAPER_MAP.iter().map(|r| r.to_string()).collect(),
            cell_size: 1.0,
            origin: [-0.7, -0.7],
            start: [11.0, 4.0],
            start_noise: 0.0,
            goal: [8.5, 12.0],
            agent_radius: 0.1,
            // A sphere of radius 0.1 and density 1000.
            agent_mass: 4.0 / 3.0 * std::f32::consts::PI * 1e-3 * 1000.0,
            motor_gear: 100.0,
            damping: 1.0,
            max_speed: 5.0,
            dt: 0.01,
            frame_skip: 4,
            actions: MazeActions::Four,
            oracle: MazeOracle::Path,
            success_threshold: 1.0,
        }
    }
}

/// The parsed layout.
#[derive(Clone)]
struct Grid {
    rows: usize,
    cols: usize,
    /// `wall[i * cols + j]`.
    wall: Vec<bool>,
    start_cell: Option<(usize, usize)>,
    goal_cell: Option<(usize, usize)>,
}

fn parse_map(map: &[String]) -> Result<Grid, String> {
    let rows = map.len();
    if rows == 0 {
        return Err("map: has no rows".into());
    }
    let cols = map[0].chars().count();
    if cols == 0 {
        return Err("map: row 0 is empty".into());
    }
    if rows * cols > MAX_MAP_CELLS {
        return Err(format!(
            "map: {rows} x {cols} cells is more than {MAX_MAP_CELLS}"
        ));
    }
    let mut wall = Vec::with_capacity(rows * cols);
    let (mut start_cell, mut goal_cell) = (None, None);
    for (i, row) in map.iter().enumerate() {
        let n = row.chars().count();
        if n != cols {
            return Err(format!("map: row {i} has {n} cells, row 0 has {cols}"));
        }
        for (j, c) in row.chars().enumerate() {
            let marker = match c {
                '#' => None,
                '.' => None,
                'S' => Some(&mut start_cell),
                'G' => Some(&mut goal_cell),
                _ => {
                    return Err(format!(
                        "map: row {i} column {j} is {c:?}; use '#', '.', 'S' or 'G'"
                    ))
                }
            };
            if let Some(slot) = marker {
                if slot.is_some() {
                    return Err(format!("map: a second {c:?} at row {i} column {j}"));
                }
                *slot = Some((i, j));
            }
            wall.push(c == '#');
        }
    }
    Ok(Grid {
        rows,
        cols,
        wall,
        start_cell,
        goal_cell,
    })
}

impl MazeParams {
    /// Checks the parameters; the error names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        Layout::new(self).map(|_| ())
    }
}

/// The validated geometry and the oracle's tables.
#[derive(Clone)]
struct Layout {
    grid: Grid,
    /// Free-cell index of each cell (`NO_CELL` for walls).
    free_index: Vec<u32>,
    /// `(i, j)` of each free cell.
    free_cells: Vec<(u16, u16)>,
    /// Free neighbours of each free cell in the order of [`FOUR_ACTIONS`] (`NO_CELL`: none).
    neighbours: Vec<[u32; 4]>,
    /// `dist[a * n + b]`: cells between free cells a and b (`UNREACHABLE`: no path).
    dist: Vec<u16>,
}

impl Layout {
    fn new(p: &MazeParams) -> Result<Layout, String> {
        positive("cell_size", p.cell_size)?;
        finite("origin", &p.origin)?;
        positive("agent_radius", p.agent_radius)?;
        if p.agent_radius >= 0.5 * p.cell_size {
            return Err(format!(
                "agent_radius: {} does not fit a corridor of one cell ({})",
                p.agent_radius, p.cell_size
            ));
        }
        non_negative("start_noise", p.start_noise)?;
        positive("agent_mass", p.agent_mass)?;
        positive("motor_gear", p.motor_gear)?;
        non_negative("damping", p.damping)?;
        positive("max_speed", p.max_speed)?;
        positive("dt", p.dt)?;
        if p.frame_skip == 0 {
            return Err("frame_skip: must be >= 1, got 0".into());
        }
        positive("success_threshold", p.success_threshold)?;
        let grid = parse_map(&p.map)?;

        let mut free_index = vec![NO_CELL; grid.wall.len()];
        let mut free_cells = Vec::new();
        for i in 0..grid.rows {
            for j in 0..grid.cols {
                if !grid.wall[i * grid.cols + j] {
                    free_index[i * grid.cols + j] = free_cells.len() as u32;
                    free_cells.push((i as u16, j as u16));
                }
            }
        }
        let n = free_cells.len();
        if n == 0 {
            return Err("map: has no free cell".into());
        }
        let neighbours: Vec<[u32; 4]> = free_cells
            .iter()
            .map(|&(i, j)| {
                FOUR_ACTIONS.map(|d| {
                    let (ni, nj) = (i as i64 + d[0] as i64, j as i64 + d[1] as i64);
                    if ni < 0 || nj < 0 || ni >= grid.rows as i64 || nj >= grid.cols as i64 {
                        NO_CELL
                    } else {
                        free_index[ni as usize * grid.cols + nj as usize]
                    }
                })
            })
            .collect();
        // All-pairs breadth-first search: n searches over n cells.
        let mut dist = vec![UNREACHABLE; n * n];
        let mut queue = VecDeque::with_capacity(n);
        for source in 0..n {
            let row = &mut dist[source * n..(source + 1) * n];
            row[source] = 0;
            queue.push_back(source as u32);
            while let Some(c) = queue.pop_front() {
                let d = row[c as usize];
                for &nb in &neighbours[c as usize] {
                    if nb != NO_CELL && row[nb as usize] == UNREACHABLE {
                        row[nb as usize] = d + 1;
                        queue.push_back(nb);
                    }
                }
            }
        }
        let layout = Layout {
            grid,
            free_index,
            free_cells,
            neighbours,
            dist,
        };

        for (name, point, marker) in [
            ("start", p.start, layout.grid.start_cell),
            ("goal", p.goal, layout.grid.goal_cell),
        ] {
            finite(name, &point)?;
            let Some(cell) = layout.cell_of(p, point) else {
                return Err(format!(
                    "{name}: ({}, {}) is outside the map",
                    point[0], point[1]
                ));
            };
            if layout.is_wall(cell.0 as i64, cell.1 as i64) {
                return Err(format!(
                    "{name}: ({}, {}) is in the wall cell ({}, {})",
                    point[0], point[1], cell.0, cell.1
                ));
            }
            if let Some(m) = marker {
                if m != cell {
                    return Err(format!(
                        "{name}: ({}, {}) is in cell ({}, {}), but the map marks ({}, {})",
                        point[0], point[1], cell.0, cell.1, m.0, m.1
                    ));
                }
            }
            let gap = layout.wall_clearance(p, point);
            if gap < p.agent_radius {
                return Err(format!(
                    "{name}: ({}, {}) is {gap} from a wall, closer than agent_radius {}",
                    point[0], point[1], p.agent_radius
                ));
            }
        }
        let (s, g) = (
            layout.free_of(p, p.start).expect("checked free"),
            layout.free_of(p, p.goal).expect("checked free"),
        );
        if layout.dist[s * n + g] == UNREACHABLE {
            return Err(format!(
                "goal: ({}, {}) cannot be reached from start ({}, {})",
                p.goal[0], p.goal[1], p.start[0], p.start[1]
            ));
        }
        Ok(layout)
    }

    fn is_wall(&self, i: i64, j: i64) -> bool {
        let g = &self.grid;
        i < 0
            || j < 0
            || i >= g.rows as i64
            || j >= g.cols as i64
            || g.wall[i as usize * g.cols + j as usize]
    }

    /// The cell containing `p`, `None` outside the map.
    fn cell_of(&self, params: &MazeParams, p: Vec2) -> Option<(usize, usize)> {
        let fi = ((p[0] - params.origin[0]) / params.cell_size).floor();
        let fj = ((p[1] - params.origin[1]) / params.cell_size).floor();
        (fi >= 0.0 && fj >= 0.0 && fi < self.grid.rows as f32 && fj < self.grid.cols as f32)
            .then_some((fi as usize, fj as usize))
    }

    /// The free-cell index of the cell containing `p`, `None` in a wall or outside the map.
    fn free_of(&self, params: &MazeParams, p: Vec2) -> Option<usize> {
        let (i, j) = self.cell_of(params, p)?;
        let k = self.free_index[i * self.grid.cols + j];
        (k != NO_CELL).then_some(k as usize)
    }

    /// Distance from `p` to the nearest wall cell among the 5 x 5 cells around it (far enough
    /// for validation: the radius is under half a cell).
    fn wall_clearance(&self, params: &MazeParams, p: Vec2) -> f32 {
        let cs = params.cell_size;
        let ci = ((p[0] - params.origin[0]) / cs).floor() as i64;
        let cj = ((p[1] - params.origin[1]) / cs).floor() as i64;
        let mut best = f32::INFINITY;
        for i in ci - 2..=ci + 2 {
            for j in cj - 2..=cj + 2 {
                if self.is_wall(i, j) {
                    let q = cell_box(params, i, j).closest_point(p);
                    best = best.min(distance(p, q));
                }
            }
        }
        best
    }
}

/// A wall cell's box.
#[derive(Clone, Copy)]
struct CellBox {
    min: Vec2,
    max: Vec2,
}

impl CellBox {
    #[inline]
    fn closest_point(&self, p: Vec2) -> Vec2 {
        [
            p[0].clamp(self.min[0], self.max[0]),
            p[1].clamp(self.min[1], self.max[1]),
        ]
    }
}

#[inline]
fn cell_box(params: &MazeParams, i: i64, j: i64) -> CellBox {
    let cs = params.cell_size;
    let min = [
        params.origin[0] + i as f32 * cs,
        params.origin[1] + j as f32 * cs,
    ];
    CellBox {
        min,
        max: [min[0] + cs, min[1] + cs],
    }
}

/// The maze environment. Observation: `(x, y, vx, vy)`; goal space: `(x, y)`.
#[derive(Clone)]
pub struct Maze {
    params: MazeParams,
    spec: EnvSpec,
    layout: Layout,
    pos: Vec2,
    vel: Vec2,
    goal: [f32; 2],
    view: WorldView,
    /// The walls, drawn once.
    background: tiny_skia::Pixmap,
}

impl std::fmt::Debug for Maze {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Maze")
            .field("params", &self.params)
            .field("pos", &self.pos)
            .field("vel", &self.vel)
            .finish_non_exhaustive()
    }
}

impl Default for Maze {
    fn default() -> Self {
        Maze::new(MazeParams::default()).expect("the default parameters are valid")
    }
}

impl Maze {
    /// The environment for `params`, after [`MazeParams::validate`].
    pub fn new(params: MazeParams) -> Result<Self, String> {
        let layout = Layout::new(&params)?;
        let (rows, cols) = (layout.grid.rows, layout.grid.cols);
        let min = params.origin;
        let max = [
            min[0] + rows as f32 * params.cell_size,
            min[1] + cols as f32 * params.cell_size,
        ];
        let view = WorldView::new(min, max);
        let mut background = white_canvas();
        let mut walls = Vec::new();
        for i in 0..rows as i64 {
            for j in 0..cols as i64 {
                if layout.is_wall(i, j) {
                    let b = cell_box(&params, i, j);
                    walls.push((b.min, b.max));
                }
            }
        }
        fill_rects(&mut background, &view, &walls, WALL_RGB);
        let n_actions = match params.actions {
            MazeActions::Four => 4,
            MazeActions::Nine => 9,
        };
        Ok(Maze {
            spec: EnvSpec {
                name: "maze",
                description: "The blue dot drives through a large maze; which dot is closer to \
                              the green goal, counting the way along the corridors?",
                obs_dim: 4,
                goal_range: 0..2,
                action_space: ActionSpace::Discrete { n: n_actions },
                num_subtasks: 1,
            },
            pos: params.start,
            vel: [0.0, 0.0],
            goal: params.goal,
            layout,
            view,
            background,
            params,
        })
    }

    pub fn params(&self) -> &MazeParams {
        &self.params
    }

    /// The agent's current position.
    pub fn position(&self) -> [f32; 2] {
        self.pos
    }

    /// The agent's current velocity.
    pub fn velocity(&self) -> [f32; 2] {
        self.vel
    }

    /// `(rows, cols)` of the map.
    pub fn grid_size(&self) -> (usize, usize) {
        (self.layout.grid.rows, self.layout.grid.cols)
    }

    /// Whether cell `(i, j)` is a wall (outside the map is).
    pub fn is_wall(&self, i: i64, j: i64) -> bool {
        self.layout.is_wall(i, j)
    }

    /// The cell `(i, j)` containing a point, `None` outside the map.
    pub fn cell_of(&self, p: [f32; 2]) -> Option<(usize, usize)> {
        self.layout.cell_of(&self.params, p)
    }

    /// The centre of cell `(i, j)`.
    pub fn cell_centre(&self, cell: (usize, usize)) -> [f32; 2] {
        let cs = self.params.cell_size;
        [
            self.params.origin[0] + (cell.0 as f32 + 0.5) * cs,
            self.params.origin[1] + (cell.1 as f32 + 0.5) * cs,
        ]
    }

    /// Distance from a point to the nearest wall surface.
    pub fn wall_clearance(&self, p: [f32; 2]) -> f32 {
        self.layout.wall_clearance(&self.params, p)
    }

    /// Cells on the shortest corridor between two free cells (0 for the same cell), `None`
    /// when either is a wall or no corridor joins them.
    pub fn cell_distance(&self, a: (usize, usize), b: (usize, usize)) -> Option<usize> {
        let cols = self.layout.grid.cols;
        if a.0 >= self.layout.grid.rows
            || b.0 >= self.layout.grid.rows
            || a.1 >= cols
            || b.1 >= cols
        {
            return None;
        }
        let (fa, fb) = (
            self.layout.free_index[a.0 * cols + a.1],
            self.layout.free_index[b.0 * cols + b.1],
        );
        if fa == NO_CELL || fb == NO_CELL {
            return None;
        }
        let n = self.layout.free_cells.len();
        let d = self.layout.dist[fa as usize * n + fb as usize];
        (d != UNREACHABLE).then_some(d as usize)
    }

    /// The free cells next to `cell` in the order of [`FOUR_ACTIONS`] (`None`: a wall).
    pub fn free_neighbours(&self, cell: (usize, usize)) -> [Option<(usize, usize)>; 4] {
        let (rows, cols) = (self.layout.grid.rows, self.layout.grid.cols);
        if cell.0 >= rows || cell.1 >= cols {
            return [None; 4];
        }
        let k = self.layout.free_index[cell.0 * cols + cell.1];
        if k == NO_CELL {
            return [None; 4];
        }
        self.layout.neighbours[k as usize].map(|nb| {
            (nb != NO_CELL).then(|| {
                let (i, j) = self.layout.free_cells[nb as usize];
                (i as usize, j as usize)
            })
        })
    }

    /// Puts the agent at `pos` with velocity `vel` (pushed out of any wall it overlaps, losing
    /// the velocity into it), e.g. to replay a state.
    pub fn set_state(&mut self, pos: [f32; 2], vel: [f32; 2]) {
        self.pos = pos;
        self.vel = vel;
        self.resolve_contacts();
    }

    /// Pushes the agent's disc out of the walls it overlaps, deepest contact first, and removes
    /// the velocity into each wall it was pushed out of.
    fn resolve_contacts(&mut self) {
        let p = &self.params;
        let (r, cs) = (p.agent_radius, p.cell_size);
        for _ in 0..MAX_PUSH_PASSES {
            let pos = self.pos;
            let i0 = ((pos[0] - r - p.origin[0]) / cs).floor() as i64;
            let i1 = ((pos[0] + r - p.origin[0]) / cs).floor() as i64;
            let j0 = ((pos[1] - r - p.origin[1]) / cs).floor() as i64;
            let j1 = ((pos[1] + r - p.origin[1]) / cs).floor() as i64;
            // (depth, pushed-out position, outward normal)
            let mut deepest: Option<(f32, Vec2, Vec2)> = None;
            for i in i0..=i1 {
                for j in j0..=j1 {
                    if !self.layout.is_wall(i, j) {
                        continue;
                    }
                    let b = cell_box(p, i, j);
                    let q = b.closest_point(pos);
                    let d = [pos[0] - q[0], pos[1] - q[1]];
                    let d_sq = d[0] * d[0] + d[1] * d[1];
                    let reach = r - CONTACT_SLOP;
                    if d_sq >= reach * reach {
                        continue;
                    }
                    let (depth, out, normal) = if d_sq > 1e-20 {
                        let len = d_sq.sqrt();
                        let n = [d[0] / len, d[1] / len];
                        (r - len, [q[0] + n[0] * r, q[1] + n[1] * r], n)
                    } else {
                        inside_push_out(&b, pos, r)
                    };
                    if deepest.is_none_or(|(dd, _, _)| depth > dd) {
                        deepest = Some((depth, out, normal));
                    }
                }
            }
            let Some((_, out, n)) = deepest else { break };
            self.pos = out;
            let vn = self.vel[0] * n[0] + self.vel[1] * n[1];
            if vn < 0.0 {
                self.vel = [self.vel[0] - vn * n[0], self.vel[1] - vn * n[1]];
            }
        }
    }

    /// Integrates one action's `frame_skip` steps under `force` (per axis, in `[-1, 1]`).
    fn apply(&mut self, force: [f32; 2]) {
        let p = &self.params;
        let vmax = p.max_speed;
        self.vel = [
            self.vel[0].clamp(-vmax, vmax),
            self.vel[1].clamp(-vmax, vmax),
        ];
        let (m, h, b, gear) = (p.agent_mass, p.dt, p.damping, p.motor_gear);
        let max_piece = 0.5 * p.agent_radius;
        for _ in 0..p.frame_skip {
            // Semi-implicit Euler, implicit in the damping (MuJoCo's Euler integrator).
            for (v, f) in self.vel.iter_mut().zip(force) {
                *v = (m * *v + h * gear * f) / (m + h * b);
            }
            let len = (self.vel[0] * self.vel[0] + self.vel[1] * self.vel[1]).sqrt() * h;
            let pieces = ((len / max_piece).ceil() as usize).max(1);
            let piece_dt = h / pieces as f32;
            for _ in 0..pieces {
                self.pos[0] += self.vel[0] * piece_dt;
                self.pos[1] += self.vel[1] * piece_dt;
                self.resolve_contacts();
            }
        }
    }

    fn write_obs(&self, obs: &mut [f32]) {
        obs[0] = self.pos[0];
        obs[1] = self.pos[1];
        obs[2] = self.vel[0];
        obs[3] = self.vel[1];
    }

    /// The corridor distance in cells from `a` to `g`.
    ///
    /// In one cell it is the straight distance. Otherwise, with `D` the breadth-first-search
    /// cell count between the two cells, it is `D - 1` plus the straight distances from `a` to
    /// the middle of the side by which a shortest corridor leaves `a`'s cell and from the middle
    /// of the side by which it enters `g`'s cell to `g` (over the shortest corridors, the
    /// smallest such sum). Between two cell centres that is exactly `D`; it is continuous along
    /// straight corridors and drops by up to 0.3 cells where a corridor turns. A point in a wall
    /// or outside the map, or a pair with no corridor between them, gets the number of free
    /// cells (more than any corridor) plus the straight distance.
    pub fn path_distance(&self, a: [f32; 2], g: [f32; 2]) -> f32 {
        self.distance_with(a, g, MazeOracle::Path)
    }

    fn distance_with(&self, a: Vec2, g: Vec2, oracle: MazeOracle) -> f32 {
        let cs = self.params.cell_size;
        let straight = distance(a, g) / cs;
        let l = &self.layout;
        let n = l.free_cells.len();
        let unreachable = n as f32 + straight;
        let (Some(ca), Some(cg)) = (l.free_of(&self.params, a), l.free_of(&self.params, g)) else {
            return unreachable;
        };
        if ca == cg {
            return straight;
        }
        let d = l.dist[ca * n + cg];
        if d == UNREACHABLE {
            return unreachable;
        }
        if oracle == MazeOracle::Cells {
            return d as f32;
        }
        let d = d as usize;
        let centre = |k: usize| {
            let (i, j) = l.free_cells[k];
            self.cell_centre((i as usize, j as usize))
        };
        let mid = |x: usize, y: usize| {
            let (cx, cy) = (centre(x), centre(y));
            [0.5 * (cx[0] + cy[0]), 0.5 * (cx[1] + cy[1])]
        };
        let mut best = f32::INFINITY;
        for &exit in &l.neighbours[ca] {
            if exit == NO_CELL || l.dist[exit as usize * n + cg] as usize != d - 1 {
                continue;
            }
            let leave = distance(a, mid(ca, exit as usize));
            for &entry in &l.neighbours[cg] {
                if entry == NO_CELL || l.dist[ca * n + entry as usize] as usize != d - 1 {
                    continue;
                }
                // One corridor must hold both sides: exit ... entry, D - 2 cells apart.
                if d >= 2 && l.dist[exit as usize * n + entry as usize] as usize != d - 2 {
                    continue;
                }
                let arrive = distance(mid(entry as usize, cg), g);
                best = best.min(leave + arrive);
            }
        }
        best / cs + (d - 1) as f32
    }
}

/// For a centre inside a wall box: out through the nearest side.
#[cold]
fn inside_push_out(b: &CellBox, p: Vec2, r: f32) -> (f32, Vec2, Vec2) {
    let sides = [
        (p[0] - b.min[0], [-1.0, 0.0]),
        (b.max[0] - p[0], [1.0, 0.0]),
        (p[1] - b.min[1], [0.0, -1.0]),
        (b.max[1] - p[1], [0.0, 1.0]),
    ];
    let (gap, n) = sides
        .into_iter()
        .min_by(|x, y| x.0.total_cmp(&y.0))
        .expect("four sides");
    let out = [p[0] + n[0] * (gap + r), p[1] + n[1] * (gap + r)];
    (gap + r, out, n)
}

impl Env for Maze {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut dyn rand::RngCore, obs: &mut [f32]) {
        use rand::Rng;
        self.pos = self.params.start;
        self.vel = [0.0, 0.0];
        let noise = self.params.start_noise;
        if noise > 0.0 {
            let offset = [rng.gen_range(-noise..=noise), rng.gen_range(-noise..=noise)];
            // Walk there from the (valid) start in short pieces, so no wall is crossed.
            let len = (offset[0] * offset[0] + offset[1] * offset[1]).sqrt();
            let pieces = ((len / (0.5 * self.params.agent_radius)).ceil() as usize).max(1);
            for _ in 0..pieces {
                self.pos[0] += offset[0] / pieces as f32;
                self.pos[1] += offset[1] / pieces as f32;
                self.resolve_contacts();
            }
            self.vel = [0.0, 0.0];
        }
        self.write_obs(obs);
    }

    /// # Panics
    /// On a discrete index outside the action space, or a continuous action that is not 2D.
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) {
        let force = match (action, self.params.actions) {
            (Action::Discrete(k), MazeActions::Four) => match FOUR_ACTIONS.get(k) {
                Some(&f) => f,
                None => panic!("maze has 4 actions, got index {k}"),
            },
            (Action::Discrete(_), MazeActions::Nine) | (Action::Continuous(_), _) => {
                planar_direction(action, "maze")
            }
        };
        self.apply(force);
        self.write_obs(obs);
    }

    fn final_goal(&self) -> &[f32] {
        &self.goal
    }

    fn oracle_distance(&self, obs: &[f32], goal: &[f32]) -> f32 {
        self.distance_with([obs[0], obs[1]], [goal[0], goal[1]], self.params.oracle)
    }

    /// One step of lookahead on the corridor oracle: each action simulated from `obs`
    /// (position and velocity), the one that ends closest to the goal taken.
    fn demonstrate(&self, obs: &[f32], goal: &[f32], action: &mut [f32]) -> bool {
        let n = match self.params.actions {
            MazeActions::Four => FOUR_ACTIONS.len(),
            MazeActions::Nine => 9,
        };
        let mut sim = self.clone();
        let mut next = [0.0f32; 4];
        let mut best = (f32::INFINITY, 0);
        for k in 0..n {
            sim.set_state([obs[0], obs[1]], [obs[2], obs[3]]);
            sim.step(Action::Discrete(k), &mut next);
            let d = self.oracle_distance(&next, goal);
            if d < best.0 {
                best = (d, k);
            }
        }
        action[0] = best.1 as f32;
        true
    }

    fn success(&self, obs: &[f32], goal: &[f32]) -> f32 {
        if self.oracle_distance(obs, goal) <= self.params.success_threshold {
            1.0
        } else {
            0.0
        }
    }

    fn render(&self, obs: &[f32], goal: Option<&[f32]>, out: &mut Rgb64) {
        let mut canvas = self.background.clone();
        let cs = self.params.cell_size;
        if let Some(g) = goal {
            fill_circle(
                &mut canvas,
                &self.view,
                [g[0], g[1]],
                GOAL_DRAW_RADIUS * cs,
                GOAL_RGB,
            );
        }
        fill_circle(
            &mut canvas,
            &self.view,
            [obs[0], obs[1]],
            AGENT_DRAW_RADIUS * cs,
            AGENT_RGB,
        );
        canvas_to_rgb64(&canvas, out);
    }
}
