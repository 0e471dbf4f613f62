//! A plain-text account of a saved analysis (`commnet analyze` prints it; docs quote it).

use super::file::AnalysisFile;
use super::plots::cluster_letter;
use super::study::Study;
use std::fmt::Write as _;

fn study_text(out: &mut String, st: &Study) {
    let _ = writeln!(
        out,
        "{}: {} episodes, {} car-steps, c~ from message {} ({} dims), h {} dims",
        st.label,
        st.episodes,
        st.samples.len(),
        st.hop,
        st.comm_pca.dims,
        st.hidden_pca.dims
    );
    let _ = writeln!(
        out,
        "  PCA of c~: {} [{:?}]; PCA of h: {} [{:?}]",
        st.comm_pca.ratio_label(),
        st.comm_pca.method,
        st.hidden_pca.ratio_label(),
        st.hidden_pca.method
    );
    let s = &st.silence;
    let _ = writeln!(
        out,
        "  near-silent (norm < {:.0}% of the largest): c~ {:.1}% (max |c~| {:.3}), h {:.1}% (max |h| {:.3})",
        s.threshold * 100.0,
        s.comm_silent_fraction * 100.0,
        s.comm_max_norm,
        s.hidden_silent_fraction * 100.0,
        s.hidden_max_norm
    );
    let _ = writeln!(
        out,
        "  near-silent around the mean vector (|x - mean| < {:.0}% of the largest): c~ {:.1}% (|mean c~| {:.3}), h {:.1}%",
        s.threshold * 100.0,
        s.comm_centered_silent_fraction * 100.0,
        s.comm_mean_norm,
        s.hidden_centered_silent_fraction * 100.0
    );
    let q = |p: [f32; 3]| format!("{:.2} / {:.2} / {:.2}", p[0], p[1], p[2]);
    let _ = writeln!(
        out,
        "  norm percentiles 10/50/90 as a fraction of the largest: c~ {}, h {}",
        q(s.comm_norm_percentiles),
        q(s.hidden_norm_percentiles)
    );
    let sil: Vec<String> = st
        .clustering
        .silhouette
        .iter()
        .map(|(k, v)| format!("{k}:{v:.2}"))
        .collect();
    let _ = writeln!(
        out,
        "  k-means: k = {} (silhouette {}); braking rate {:.1}% of car-steps, {:.1}% of listener-steps",
        st.clustering.k,
        if sil.is_empty() {
            "-".into()
        } else {
            sil.join(" ")
        },
        st.brake_rate * 100.0,
        st.listener_brake_rate * 100.0
    );
    for c in &st.clusters {
        let cells: Vec<String> = c
            .cells
            .iter()
            .take(4)
            .map(|x| format!("({},{})x{}", x.row, x.col, x.count))
            .collect();
        let _ = writeln!(
            out,
            "  {} {:>6} vectors  |c~| {:6.3}  silent {:5.1}%  emitter brakes {:5.1}%  other braked {:5.1}%  listeners brake {:5.1}%  at {}",
            cluster_letter(c.id),
            c.size,
            c.mean_norm,
            c.silent_fraction * 100.0,
            c.emitter_brake_rate * 100.0,
            c.other_brake_rate * 100.0,
            c.listener_brake_rate * 100.0,
            cells.join(" ")
        );
    }
}

/// The whole analysis as text.
pub fn summary(a: &AnalysisFile) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "analysis of {} ({}; {}), eval seed {}, hardness {}",
        a.run, a.task, a.model, a.settings.eval_seed, a.settings.hardness
    );
    if let Some(t) = &a.traffic {
        study_text(&mut out, &t.main);
        match (&t.probe, &t.probe_note) {
            (Some(p), _) => study_text(&mut out, p),
            (None, Some(n)) => {
                let _ = writeln!(out, "probe: none ({n})");
            }
            _ => {}
        }
    }
    if let Some(c) = &a.combat {
        study_text(&mut out, &c.main);
        let _ = writeln!(
            out,
            "  (combat: the braking columns count shots: emitter shot, another marine shot, listeners shot)"
        );
        for (title, rows) in [("by action", &c.by_act), ("by health", &c.by_health)] {
            let _ = writeln!(out, "  {title}:");
            for r in rows {
                let mix: Vec<String> = r
                    .per_cluster
                    .iter()
                    .enumerate()
                    .map(|(k, n)| format!("{}:{n}", cluster_letter(k)))
                    .collect();
                let _ = writeln!(
                    out,
                    "    {:<6} {:>6} samples ({:5.1}%)  |c~| {:6.3}  |h| {:6.3}  c~ at ({:+.2}, {:+.2})  shoots {:5.1}%  clusters {}",
                    r.group,
                    r.samples,
                    r.share * 100.0,
                    r.mean_comm_norm,
                    r.mean_hidden_norm,
                    r.comm_centre[0],
                    r.comm_centre[1],
                    r.shoot_rate * 100.0,
                    mix.join(" ")
                );
            }
        }
    }
    if let Some(l) = &a.levers {
        let rho = |v: &[f64]| {
            v.iter()
                .enumerate()
                .map(|(i, r)| format!("PC{} {r:+.3}", i + 1))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            out,
            "levers: {} games ({:.1}% all distinct), {} agents, hidden states of {} dims; PCA {}",
            l.games,
            l.success_rate * 100.0,
            l.samples.len(),
            l.dims,
            l.pca.ratio_label()
        );
        let _ = writeln!(out, "  Spearman with the agent ID: {}", rho(&l.spearman_id));
        let _ = writeln!(
            out,
            "  Spearman with the in-game rank: {}",
            rho(&l.spearman_rank)
        );
    }
    out
}
