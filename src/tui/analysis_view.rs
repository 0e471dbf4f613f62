//! State of the Analysis view: a saved analysis (or the error that stopped it loading), the
//! selected cluster and study, and the per-cluster point lists the scatter plots draw, built
//! once on load so a frame only paints. A combat analysis groups its points by what the emitter
//! did (move, stay, shoot) instead of by cluster.

use crate::analysis::study::Study;
use crate::analysis::{AnalysisFile, analysis_path};
use std::path::Path;

/// Which per-cell map is drawn beside the cluster table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapKind {
    /// Where the selected cluster (or every vector) was emitted.
    Emitted,
    /// Mean norm of c~ per cell (Appendix D, left).
    CommNorm,
    /// Braking rate per cell (Appendix D, right).
    Brakes,
    /// Mean attention received per cell at round r (targeted attention).
    Attention(usize),
    /// Communication gate's open rate per cell.
    GateOpen,
}

impl MapKind {
    pub fn title(self) -> String {
        match self {
            MapKind::Emitted => "emitted at".into(),
            MapKind::CommNorm => "mean |c~| per cell".into(),
            MapKind::Brakes => "braking rate per cell".into(),
            MapKind::Attention(r) => format!("attention received, round {}", r + 1),
            MapKind::GateOpen => "gate open rate per cell".into(),
        }
    }
}

/// Points of one study, per cluster, on (PC1, PC2) and (PC1, PC3).
pub struct ScatterPoints {
    /// `[cluster][point]`.
    pub comm: Vec<Vec<(f64, f64)>>,
    pub hidden: Vec<Vec<(f64, f64)>>,
    pub comm_pc3: Vec<Vec<(f64, f64)>>,
    pub hidden_pc3: Vec<Vec<(f64, f64)>>,
    pub comm_bounds: [(f64, f64); 3],
    pub hidden_bounds: [(f64, f64); 3],
    /// Vectors emitted per grid cell (row-major like the study's heat maps): `[cluster][cell]`,
    /// with every cluster together last, so the "emitted at" map needs no pass over the samples.
    pub emitted: Vec<Vec<u32>>,
}

fn bounds(pts: impl Iterator<Item = [f32; 3]>) -> [(f64, f64); 3] {
    let mut b = [(f64::MAX, f64::MIN); 3];
    for p in pts {
        for (bi, &v) in b.iter_mut().zip(&p) {
            bi.0 = bi.0.min(v as f64);
            bi.1 = bi.1.max(v as f64);
        }
    }
    b.map(|(lo, hi)| {
        if lo > hi {
            (-1.0, 1.0)
        } else {
            let pad = ((hi - lo) * 0.05).max(1e-3);
            (lo - pad, hi + pad)
        }
    })
}

impl ScatterPoints {
    /// Points of `st` by c~ cluster, on the axes fitted to `axes_of` (the probe is drawn in
    /// the main study's frame, so its points land where Fig. 3's clusters are).
    fn new(st: &Study, axes_of: &Study) -> ScatterPoints {
        ScatterPoints::grouped(st, axes_of, st.clustering.k, |x| x.cluster as usize)
    }

    /// Points of `st` in `k` groups given by `group_of` (combat: what the emitter did).
    fn grouped(
        st: &Study,
        axes_of: &Study,
        k: usize,
        group_of: impl Fn(&crate::analysis::study::Sample) -> usize,
    ) -> ScatterPoints {
        let mut s = ScatterPoints {
            comm: vec![Vec::new(); k],
            hidden: vec![Vec::new(); k],
            comm_pc3: vec![Vec::new(); k],
            hidden_pc3: vec![Vec::new(); k],
            comm_bounds: bounds(axes_of.samples.iter().map(|x| x.comm)),
            hidden_bounds: bounds(axes_of.samples.iter().map(|x| x.hidden)),
            emitted: vec![vec![0; st.heat.rows * st.heat.cols]; k + 1],
        };
        for x in &st.samples {
            let c = group_of(x).min(k.saturating_sub(1));
            if let Some(i) = st.heat.index(x.row, x.col) {
                s.emitted[c][i] += 1;
                s.emitted[k][i] += 1;
            }
            s.comm[c].push((x.comm[0] as f64, x.comm[1] as f64));
            s.hidden[c].push((x.hidden[0] as f64, x.hidden[1] as f64));
            s.comm_pc3[c].push((x.comm[0] as f64, x.comm[2] as f64));
            s.hidden_pc3[c].push((x.hidden[0] as f64, x.hidden[2] as f64));
        }
        s
    }
}

/// Lever points binned by ID into `bins` colour bands, on (PC1, PC2) and (PC1, PC3).
pub struct LeverPoints {
    pub by_band: Vec<Vec<(f64, f64)>>,
    pub by_band_pc3: Vec<Vec<(f64, f64)>>,
    pub bounds: [(f64, f64); 3],
    pub max_id: u32,
}

pub const LEVER_BANDS: usize = 8;

pub struct AnalysisView {
    pub run: String,
    pub file: Result<AnalysisFile, String>,
    /// `None`: every cluster; `Some(c)`: cluster c highlighted.
    pub cluster: Option<usize>,
    pub probe: bool,
    pub map: MapKind,
    /// Vertical axis PC3 instead of PC2.
    pub pc3: bool,
    pub main_points: Option<ScatterPoints>,
    pub probe_points: Option<ScatterPoints>,
    pub lever_points: Option<LeverPoints>,
    /// The run has no saved analysis at all (as opposed to an unreadable one).
    pub missing: bool,
}

impl AnalysisView {
    /// Load the analysis saved under a run folder.
    pub fn load(run: &str, run_dir: &Path) -> AnalysisView {
        let file = AnalysisFile::load(&analysis_path(run_dir)).map_err(|e| e.to_string());
        AnalysisView::from_file(run, file)
    }

    pub fn from_file(run: &str, file: Result<AnalysisFile, String>) -> AnalysisView {
        let mut v = AnalysisView {
            run: run.into(),
            file,
            cluster: None,
            probe: false,
            map: MapKind::Emitted,
            pc3: false,
            main_points: None,
            probe_points: None,
            lever_points: None,
            missing: false,
        };
        if let Ok(f) = &v.file {
            if let Some(t) = &f.traffic {
                v.main_points = Some(ScatterPoints::new(&t.main, &t.main));
                v.probe_points = t.probe.as_ref().map(|p| ScatterPoints::new(p, &t.main));
            }
            if let Some(c) = &f.combat {
                let k = crate::analysis::combat::ACTS.len();
                v.main_points = Some(ScatterPoints::grouped(&c.main, &c.main, k, |x| {
                    x.act.map_or(1, |a| a as usize)
                }));
            }
            if let Some(l) = &f.levers {
                let max_id = l.samples.iter().map(|s| s.id).max().unwrap_or(1).max(1);
                let mut by_band = vec![Vec::new(); LEVER_BANDS];
                let mut by_band_pc3 = vec![Vec::new(); LEVER_BANDS];
                for s in &l.samples {
                    let b = ((s.id as usize * LEVER_BANDS) / (max_id as usize + 1))
                        .min(LEVER_BANDS - 1);
                    by_band[b].push((s.coords[0] as f64, s.coords[1] as f64));
                    by_band_pc3[b].push((s.coords[0] as f64, s.coords[2] as f64));
                }
                v.lever_points = Some(LeverPoints {
                    by_band,
                    by_band_pc3,
                    bounds: bounds(l.samples.iter().map(|s| s.coords)),
                    max_id,
                });
            }
        }
        v
    }

    /// The study on screen (main, or the probe when toggled and present).
    pub fn study(&self) -> Option<&Study> {
        let file = self.file.as_ref().ok()?;
        if let Some(c) = &file.combat {
            return Some(&c.main);
        }
        let t = file.traffic.as_ref()?;
        if self.probe {
            t.probe.as_ref().or(Some(&t.main))
        } else {
            Some(&t.main)
        }
    }

    pub fn points(&self) -> Option<&ScatterPoints> {
        if self.probe && self.probe_points.is_some() {
            self.probe_points.as_ref()
        } else {
            self.main_points.as_ref()
        }
    }

    /// Groups the points are drawn in: c~ clusters, or combat's kinds of action.
    fn k(&self) -> usize {
        self.points().map_or(0, |p| p.comm.len())
    }

    /// Step the group selection (cluster, or combat's kind of action): all -> A -> B -> ... -> all.
    pub fn select(&mut self, delta: i32) {
        let k = self.k();
        if k == 0 {
            return;
        }
        let n = k as i32 + 1;
        let cur = self.cluster.map_or(0, |c| c as i32 + 1);
        let next = (cur + delta).rem_euclid(n);
        self.cluster = (next > 0).then(|| next as usize - 1);
    }

    /// The maps this analysis can draw, in the order `m` steps through them: the study's
    /// three, then the listening maps it holds (attention per round, the gate).
    pub fn maps(&self) -> Vec<MapKind> {
        let mut out = vec![MapKind::Emitted, MapKind::CommNorm, MapKind::Brakes];
        if let Some(l) = self.file.as_ref().ok().and_then(|f| f.listening.as_ref()) {
            out.extend((0..l.attention.len()).map(MapKind::Attention));
            if l.gate_open.is_some() {
                out.push(MapKind::GateOpen);
            }
        }
        out
    }

    /// The next map (`m`), wrapping.
    pub fn next_map(&mut self) {
        let maps = self.maps();
        let i = maps.iter().position(|&m| m == self.map).unwrap_or(0);
        self.map = maps[(i + 1) % maps.len()];
    }

    /// Toggle the two-car probe; says why not when there is none.
    pub fn toggle_probe(&mut self) -> Result<(), String> {
        let t = self
            .file
            .as_ref()
            .map_err(|e| e.clone())?
            .traffic
            .as_ref()
            .ok_or("the probe is a traffic-junction analysis")?;
        if t.probe.is_none() {
            return Err(format!(
                "no two-car probe in this analysis ({})",
                t.probe_note.clone().unwrap_or_default()
            ));
        }
        self.probe = !self.probe;
        Ok(())
    }
}
