//! The BA stage over [`matchfuse::mapping::adjust`] (depth check, line process,
//! bundle adjustment): keyed by the matching key and the BA config; writes
//! `fragments_optimised.log`, `ba_problem.txt` and `ba.json`.

use super::features::load_features;
use super::runner::{config_key, Cache, Ctx, Runner};
use matchfuse::error::{Error, Result};
use matchfuse::geometry::Pose;
use matchfuse::io::trajectory::{log_to_trajectory, read_log, trajectory_to_log, write_log};
use matchfuse::mapping::{adjust, AdjustInput, BaSection, FragmentObs, Link};
use matchfuse::registration::fragment_pairs::PairRecord;
use matchfuse::util::atomic::{write_bytes, write_file};

/// Returns the stage key, the optimised fragment poses (as
/// `fragments_optimised.log` holds them) and the BA section.
pub(crate) fn ba_stage(
    runner: &mut Runner,
    cx: &Ctx,
    key_match: &str,
    links_ok: &[bool],
    records: &[PairRecord],
) -> Result<(String, Vec<Pose>, BaSection)> {
    // Odometry: the fragment stage's chained bases and links.
    let bases = cx.frags.read_bases()?;
    let links: Vec<Link> = (0..bases.len().saturating_sub(1))
        .map(|k| Link { relative: bases[k].inverse() * bases[k + 1], ok: links_ok.get(k).copied().unwrap_or(true) })
        .collect();
    let opt_path = cx.result_dir.join("fragments_optimised.log");
    let key = config_key("ba", &[key_match], &cx.p.ba);
    let section: BaSection = runner.stage(Cache::Result.stage("ba", &key, std::slice::from_ref(&opt_path)), || {
        let loaded = (0..bases.len()).map(|k| load_features(cx, k)).collect::<Result<Vec<_>>>()?;
        let frags: Vec<FragmentObs> =
            loaded.iter().map(|(g, c)| FragmentObs { sources: [g.as_ref(), c.as_ref()] }).collect();
        let input = AdjustInput {
            ds: cx.ds,
            set: &cx.frags,
            frags: &frags,
            records,
            bases: &bases,
            links: &links,
            cfg: &cx.p.ba,
        };
        let (poses, section, problem) = adjust(&input)?;
        for l in section.summary_lines() {
            eprintln!("{l}");
        }
        // The problem itself, for tools/bench_ba.
        let bp = cx.result_dir.join("ba_problem.txt");
        let params = matchfuse::ba::BaParams::from_config(&cx.p.ba);
        write_file(&bp, |w| matchfuse::ba::write_text(&problem, &params, w).map_err(|e| Error::io(&bp, e)))?;
        write_file(&opt_path, |w| write_log(w, &trajectory_to_log(&poses)).map_err(|e| Error::io(&opt_path, e)))?;
        let json = serde_json::to_string_pretty(&section).expect("json");
        write_bytes(&cx.result_dir.join("ba.json"), json.as_bytes())?;
        Ok(section)
    })?;
    runner.report.section("ba", &section);
    let poses = log_to_trajectory(&read_log(&opt_path)?, &opt_path)?;
    Ok((key, poses, section))
}
