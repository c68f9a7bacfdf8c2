//! From case summaries to numbers: QoI values, Richardson along every refinement knob (per
//! group of the other knobs' values), the reference each case's error is measured against,
//! and the errors.

use serde::Serialize;

use super::richardson::{self, Sequence};
use super::runner::CaseResult;
use super::spec::{as_f64, format_value, Case, Mode, Study};
use super::StudyError;

/// Look up a dotted path in a summary; a path not found at the top level is looked up under
/// `qoi.`. Numbers only (booleans count as 0/1).
pub fn resolve(summary: &serde_json::Value, path: &str) -> Option<f64> {
    let walk = |root: &serde_json::Value| -> Option<f64> {
        let mut cur = root;
        for seg in path.split('.') {
            cur = match cur {
                serde_json::Value::Object(m) => m.get(seg)?,
                serde_json::Value::Array(a) => a.get(seg.parse::<usize>().ok()?)?,
                _ => return None,
            };
        }
        match cur {
            serde_json::Value::Number(n) => n.as_f64(),
            serde_json::Value::Bool(b) => Some(f64::from(u8::from(*b))),
            _ => None,
        }
    };
    walk(summary).or_else(|| summary.get("qoi").and_then(walk))
}

/// Every numeric dotted path of a summary, outside the resolved scene and the stage table.
pub fn numeric_paths(summary: &serde_json::Value) -> Vec<String> {
    fn rec(v: &serde_json::Value, prefix: &str, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    if prefix.is_empty() && (k == "scene" || k == "stages" || k == "version") {
                        continue;
                    }
                    let p = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                    rec(x, &p, out);
                }
            }
            serde_json::Value::Number(_) => out.push(prefix.to_owned()),
            _ => {}
        }
    }
    let mut out = Vec::new();
    rec(summary, "", &mut out);
    out
}

/// Fail early (bad input) when a QoI of the study is not in the first successful summary.
pub fn check_qoi_paths(study: &Study, first_ok: &CaseResult) -> Result<(), StudyError> {
    let Some(s) = &first_ok.summary else { return Ok(()) };
    for (i, q) in study.qoi.iter().enumerate() {
        if resolve(s, q).is_none() {
            return Err(StudyError::input(
                format!("qoi.{i}"),
                format!(
                    "`{q}` is neither a number in {} nor under its `qoi` (numbers there: {})",
                    first_ok.dir.join("summary.json").display(),
                    numeric_paths(s).join(", ")
                ),
            ));
        }
    }
    Ok(())
}

/// What a case's error is measured against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceKind {
    /// The Richardson extrapolation of the case's group.
    Richardson,
    /// The finest case of the group (when Richardson gave no value or several knobs refine).
    FinestCase,
    /// The study's `exact` value.
    Exact,
}

/// The cheapest case that meets one accuracy target of `[accuracy]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Cheapest {
    /// The target.
    pub target: f64,
    /// The case (1-based), `None` when no case meets it.
    pub case: Option<usize>,
    /// Its wall time [s].
    pub wall_s: Option<f64>,
    /// Its accuracy figure.
    pub error: Option<f64>,
    /// Its knob values (`key=value`).
    pub knobs: Vec<String>,
}

/// Richardson along one refinement knob for one QoI and one group of the other knobs.
#[derive(Debug, Clone, Serialize)]
pub struct RichardsonRow {
    /// The QoI.
    pub qoi: String,
    /// The refinement knob.
    pub knob: String,
    /// The size map of the knob (`h`, `dt`, `1/n`).
    pub size: &'static str,
    /// The other knobs' values that define the group (`key=value`).
    pub group: Vec<String>,
    /// Case numbers, coarse to fine.
    pub cases: Vec<usize>,
    /// Sizes, values and the estimate of every consecutive triple.
    #[serde(flatten)]
    pub sequence: Sequence,
    /// The order the study expects, if it said.
    pub expected_order: Option<f64>,
}

impl RichardsonRow {
    /// Observed order of the finest triple.
    pub fn order(&self) -> Option<f64> {
        self.sequence.finest.and_then(|e| e.order)
    }

    /// Extrapolated value of the finest triple.
    pub fn extrapolated(&self) -> Option<f64> {
        self.sequence.finest.and_then(|e| e.extrapolated)
    }
}

/// Values, Richardson rows, references and errors of a study.
#[derive(Debug, Clone, Default)]
pub struct Analysis {
    /// `values[case][qoi]` (cases in run order; `None` for failed cases or missing QoIs).
    pub values: Vec<Vec<Option<f64>>>,
    /// Richardson estimates.
    pub richardson: Vec<RichardsonRow>,
    /// `reference[case][qoi]`: the value the case's error is measured against, and its kind.
    pub reference: Vec<Vec<Option<(f64, ReferenceKind)>>>,
    /// `error[case][qoi]` = |q − reference|.
    pub error: Vec<Vec<Option<f64>>>,
    /// `accuracy[case]`: sqrt(mean of error² over `[accuracy].qoi`) / scale (`None` without
    /// `[accuracy]` or when an error is missing).
    pub accuracy: Vec<Option<f64>>,
    /// The cheapest case per target of `[accuracy]`.
    pub cheapest: Vec<Cheapest>,
}

/// The group key of a case with respect to knob `skip`: the other knobs' `key=value`.
fn group_of(study: &Study, case: &Case, skip: &[usize]) -> Vec<String> {
    if study.mode == Mode::Zip {
        return Vec::new();
    }
    study
        .knobs
        .iter()
        .zip(&case.values)
        .enumerate()
        .filter(|(i, _)| !skip.contains(i))
        .map(|(_, (k, v))| format!("{}={}", k.key, format_value(v)))
        .collect()
}

/// Analyse the results of `cases`.
pub fn analyse(study: &Study, cases: &[Case], results: &[CaseResult]) -> Analysis {
    let nq = study.qoi.len();
    let values: Vec<Vec<Option<f64>>> = results
        .iter()
        .map(|r| match (&r.summary, r.is_ok()) {
            (Some(s), true) => study.qoi.iter().map(|q| resolve(s, q)).collect(),
            _ => vec![None; nq],
        })
        .collect();
    let refine: Vec<usize> = (0..study.knobs.len()).filter(|&i| study.knobs[i].refinement).collect();
    let size_of = |case: &Case, k: usize| as_f64(&case.values[k]).map(|v| study.knobs[k].size.size(v));

    // Richardson along each refinement knob, per group of the other knobs' values.
    let mut richardson = Vec::new();
    for &k in &refine {
        let knob = &study.knobs[k];
        let mut groups: Vec<(Vec<String>, Vec<usize>)> = Vec::new();
        for (ci, c) in cases.iter().enumerate() {
            let g = group_of(study, c, &[k]);
            match groups.iter_mut().find(|(key, _)| *key == g) {
                Some((_, v)) => v.push(ci),
                None => groups.push((g, vec![ci])),
            }
        }
        for (qi, q) in study.qoi.iter().enumerate() {
            for (g, members) in &groups {
                let mut pts: Vec<(f64, f64, usize)> = members
                    .iter()
                    .filter_map(|&ci| Some((size_of(&cases[ci], k)?, values[ci][qi]?, cases[ci].index)))
                    .collect();
                pts.sort_by(|a, b| b.0.total_cmp(&a.0));
                let pairs: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1)).collect();
                richardson.push(RichardsonRow {
                    qoi: q.clone(),
                    knob: knob.key.clone(),
                    size: knob.size.name(),
                    group: g.clone(),
                    cases: pts.iter().map(|p| p.2).collect(),
                    sequence: richardson::sequence(&pairs),
                    expected_order: knob.expected_order,
                });
            }
        }
    }

    // References: Richardson of the case's group along the single refinement knob (or the
    // first, in zip mode), else the finest case of the group over all refinement knobs.
    let mut reference = vec![vec![None; nq]; cases.len()];
    let mut error = vec![vec![None; nq]; cases.len()];
    if !refine.is_empty() || study.exact.iter().any(Option::is_some) {
        let single = refine.len() == 1 || study.mode == Mode::Zip;
        for (ci, c) in cases.iter().enumerate() {
            let g_all = group_of(study, c, &refine);
            for (qi, q) in study.qoi.iter().enumerate() {
                let mut r = study.exact[qi].map(|v| (v, ReferenceKind::Exact));
                if r.is_none() && refine.is_empty() {
                    continue;
                }
                if r.is_none() && single {
                    let k = &study.knobs[refine[0]].key;
                    let g = group_of(study, c, &refine[..1]);
                    r = richardson
                        .iter()
                        .find(|row| row.qoi == *q && row.knob == *k && row.group == g)
                        .and_then(RichardsonRow::extrapolated)
                        .map(|v| (v, ReferenceKind::Richardson));
                }
                if r.is_none() {
                    // The finest case: smallest sizes, compared knob by knob in knob order.
                    let finest = cases
                        .iter()
                        .enumerate()
                        .filter(|(j, o)| group_of(study, o, &refine) == g_all && values[*j][qi].is_some())
                        .min_by(|(_, a), (_, b)| {
                            let ka: Vec<f64> =
                                refine.iter().map(|&k| size_of(a, k).unwrap_or(f64::INFINITY)).collect();
                            let kb: Vec<f64> =
                                refine.iter().map(|&k| size_of(b, k).unwrap_or(f64::INFINITY)).collect();
                            let sum = |v: &[f64]| v.iter().map(|x| x.ln()).sum::<f64>();
                            sum(&ka)
                                .total_cmp(&sum(&kb))
                                .then_with(|| ka.partial_cmp(&kb).unwrap_or(std::cmp::Ordering::Equal))
                        })
                        .map(|(j, _)| j);
                    r = finest.and_then(|j| values[j][qi]).map(|v| (v, ReferenceKind::FinestCase));
                }
                reference[ci][qi] = r;
                error[ci][qi] = match (values[ci][qi], r) {
                    (Some(v), Some((rv, _))) => Some((v - rv).abs()),
                    _ => None,
                };
            }
        }
    }
    let (accuracy, cheapest) = accuracy_of(study, cases, results, &error);
    Analysis { values, richardson, reference, error, accuracy, cheapest }
}

/// The pooled error of every case and the cheapest case per target (least wall time among
/// the successful cases that meet it; ties to the earlier case).
fn accuracy_of(
    study: &Study,
    cases: &[Case],
    results: &[CaseResult],
    error: &[Vec<Option<f64>>],
) -> (Vec<Option<f64>>, Vec<Cheapest>) {
    let Some(acc) = &study.accuracy else { return (vec![None; cases.len()], Vec::new()) };
    let pooled: Vec<Option<f64>> = error
        .iter()
        .map(|e| {
            let sq: Option<f64> = acc.qoi.iter().map(|&qi| e[qi].map(|x| x * x)).sum();
            sq.map(|s| (s / acc.qoi.len() as f64).sqrt() / acc.scale)
        })
        .collect();
    let wall = |ci: usize| results[ci].summary.as_ref().and_then(|s| resolve(s, "wall_s"));
    let cheapest = acc
        .targets
        .iter()
        .map(|&target| {
            let best = (0..cases.len())
                .filter(|&ci| results[ci].is_ok() && pooled[ci].is_some_and(|e| e <= target))
                .filter_map(|ci| Some((ci, wall(ci)?)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                Some((ci, w)) => Cheapest {
                    target,
                    case: Some(cases[ci].index),
                    wall_s: Some(w),
                    error: pooled[ci],
                    knobs: cases[ci].overrides(&study.knobs),
                },
                None => Cheapest { target, case: None, wall_s: None, error: None, knobs: Vec::new() },
            }
        })
        .collect();
    (pooled, cheapest)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::runner::Status;
    use std::path::PathBuf;

    fn study(text: &str) -> Study {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("jobs/studies/x.toml");
        crate::study::spec::parse(text, &p).unwrap()
    }

    fn result(summary: serde_json::Value) -> CaseResult {
        CaseResult {
            status: Status::Ok,
            message: String::new(),
            exit_code: Some(0),
            elapsed_s: 0.1,
            summary: Some(summary),
            stderr_tail: String::new(),
            dir: PathBuf::from("x"),
        }
    }

    #[test]
    fn resolve_falls_back_to_qoi() {
        let s = serde_json::json!({"wall_s": 1.5, "qoi": {"max_temperature_K": 300.0}, "energy": {"relative_error": 1e-15}});
        assert_eq!(resolve(&s, "max_temperature_K"), Some(300.0));
        assert_eq!(resolve(&s, "qoi.max_temperature_K"), Some(300.0));
        assert_eq!(resolve(&s, "energy.relative_error"), Some(1e-15));
        assert_eq!(resolve(&s, "wall_s"), Some(1.5));
        assert_eq!(resolve(&s, "nope"), None);
        assert!(numeric_paths(&s).contains(&"qoi.max_temperature_K".to_owned()));
    }

    #[test]
    fn synthetic_summaries_give_order_and_extrapolation_per_group() {
        // Factorial: dt refines (order 1), capacity is a plain knob with two groups.
        let st = study(
            "base = \"../scenes/cube-uniform-ci.toml\"\nqoi = [\"T\"]\n\
             [[knob]]\nkey = \"physics.capacity\"\nvalues = [\"enthalpy\", \"seed\"]\n\
             [[knob]]\nkey = \"time.dt_s\"\nvalues = [4e-8, 2e-8, 1e-8]\nrefinement = true\nexpected_order = 1\n",
        );
        let cases = crate::study::spec::cases(&st);
        let results: Vec<CaseResult> = cases
            .iter()
            .map(|c| {
                let dt = as_f64(&c.values[1]).unwrap();
                let a = if c.values[0].as_str() == Some("seed") { 1000.0 } else { 2000.0 };
                result(serde_json::json!({"qoi": {"T": a + 3e9 * dt}}))
            })
            .collect();
        let an = analyse(&st, &cases, &results);
        assert_eq!(an.richardson.len(), 2);
        for row in &an.richardson {
            assert!((row.order().unwrap() - 1.0).abs() < 1e-6);
            let a = if row.group[0].ends_with("seed") { 1000.0 } else { 2000.0 };
            assert!((row.extrapolated().unwrap() - a).abs() < 1e-6, "{row:?}");
            assert_eq!(row.cases.len(), 3);
        }
        // Case 1: enthalpy, dt = 4e-8: error 120 against the extrapolation.
        assert!((an.error[0][0].unwrap() - 120.0).abs() < 1e-6);
        assert_eq!(an.reference[0][0].unwrap().1, ReferenceKind::Richardson);
    }

    #[test]
    fn two_refinement_knobs_use_the_finest_case() {
        let st = study(
            "base = \"../scenes/cube-uniform-ci.toml\"\nqoi = [\"T\"]\n\
             [[knob]]\nkey = \"geometry.edge_length_m\"\nvalues = [2e-6, 1e-6]\nrefinement = true\n\
             [[knob]]\nkey = \"time.dt_s\"\nvalues = [2e-8, 1e-8]\nrefinement = true\n",
        );
        let cases = crate::study::spec::cases(&st);
        let results: Vec<CaseResult> = cases
            .iter()
            .map(|c| {
                let (h, dt) = (as_f64(&c.values[0]).unwrap(), as_f64(&c.values[1]).unwrap());
                result(serde_json::json!({"qoi": {"T": 1.0 + h * 1e6 + dt * 1e8}}))
            })
            .collect();
        let an = analyse(&st, &cases, &results);
        assert_eq!(an.reference[0][0].unwrap(), (3.0, ReferenceKind::FinestCase));
        assert_eq!(an.error[3][0], Some(0.0));
        assert!((an.error[0][0].unwrap() - 2.0).abs() < 1e-12);
    }

    /// Exact references and the accuracy figure: two probes with known exact values, errors
    /// that fall with the edge and grow with the time step, wall times that grow as the edge
    /// shrinks; the cheapest case per target is the one derived by hand below.
    #[test]
    fn exact_references_pick_the_cheapest_case_per_target() {
        let st = study(
            "base = \"../scenes/cube-uniform-ci.toml\"\nqoi = [\"a\", \"b\", \"max_temperature_K\"]\n\
             exact = { a = 1000.0, b = 500.0 }\n\
             [accuracy]\nscale = 100.0\ntargets = [0.05, 0.02, 0.005]\n\
             [[knob]]\nkey = \"geometry.edge_length_m\"\nvalues = [1e-5, 5e-6]\n\
             [[knob]]\nkey = \"time.dt_s\"\nvalues = [2e-6, 1e-6]\n",
        );
        assert_eq!(st.exact, vec![Some(1000.0), Some(500.0), None]);
        assert_eq!(st.accuracy.as_ref().unwrap().qoi, vec![0, 1]);
        let cases = crate::study::spec::cases(&st);
        // a errs by 4e5·h + 1e6·dt, b by twice that; the rms over (a, b) is
        // sqrt((e² + 4e²)/2) = e·sqrt(2.5), over the scale 100.
        let results: Vec<CaseResult> = cases
            .iter()
            .map(|c| {
                let (h, dt) = (as_f64(&c.values[0]).unwrap(), as_f64(&c.values[1]).unwrap());
                let e = 4e5 * h + 1e6 * dt;
                let wall = 1e-5 / h * 2e-6 / dt; // 1, 2, 2, 4 s
                result(serde_json::json!({"wall_s": wall, "qoi": {"a": 1000.0 + e, "b": 500.0 - 2.0 * e, "max_temperature_K": 1.0}}))
            })
            .collect();
        let an = analyse(&st, &cases, &results);
        assert_eq!(an.reference[0][0], Some((1000.0, ReferenceKind::Exact)));
        assert_eq!(an.reference[0][2], None, "no exact value and no refinement knob: no error");
        let e = |h: f64, dt: f64| (4e5 * h + 1e6 * dt) * 2.5f64.sqrt() / 100.0;
        // cases: (1e-5, 2e-6) 0.0949, (1e-5, 1e-6) 0.0791, (5e-6, 2e-6) 0.0711, (5e-6, 1e-6) 0.0474
        for (ci, (h, dt)) in [(1e-5, 2e-6), (1e-5, 1e-6), (5e-6, 2e-6), (5e-6, 1e-6)].into_iter().enumerate()
        {
            assert!((an.accuracy[ci].unwrap() - e(h, dt)).abs() < 1e-12, "case {ci}");
        }
        // 5 %: only case 4 (4 s) meets it; 2 % and 0.5 %: none.
        assert_eq!(an.cheapest[0].case, Some(4));
        assert_eq!(an.cheapest[0].wall_s, Some(4.0));
        assert_eq!(an.cheapest[0].knobs, vec!["geometry.edge_length_m=5e-6", "time.dt_s=1e-6"]);
        assert_eq!((an.cheapest[1].case, an.cheapest[2].case), (None, None));
        // With a ten times looser scale every case meets 5 % and 2 %: the cheapest is case 1
        // (1 s); 0.5 % only case 4 (0.474 %).
        let mut loose = st.clone();
        loose.accuracy.as_mut().unwrap().scale = 1000.0;
        let an = analyse(&loose, &cases, &results);
        let picked: Vec<Option<usize>> = an.cheapest.iter().map(|c| c.case).collect();
        assert_eq!(picked, vec![Some(1), Some(1), Some(4)]);
    }

    #[test]
    fn exact_values_are_checked() {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("jobs/studies/x.toml");
        let head = "base = \"../scenes/cube-uniform-ci.toml\"\nqoi = [\"a\"]\n";
        let knob = "[[knob]]\nkey = \"time.dt_s\"\nvalues = [1e-6]\n";
        // The knob last: top-level keys after a [[knob]] header would belong to it.
        let err = |extra: &str| {
            crate::study::spec::parse(&format!("{head}{extra}{knob}"), &p).unwrap_err().to_string()
        };
        assert!(err("exact = { b = 1.0 }\n").contains("exact.b"), "{}", err("exact = { b = 1.0 }\n"));
        assert!(err("exact = { a = nan }\n").contains("exact.a: must be a finite"));
        assert!(err("[accuracy]\nscale = 1.0\ntargets = [0.01]\n").contains("accuracy.qoi"));
        assert!(err("exact = { a = 1.0 }\n[accuracy]\nscale = 0.0\ntargets = [0.01]\n")
            .contains("accuracy.scale"));
        assert!(err("exact = { a = 1.0 }\n[accuracy]\nscale = 1.0\ntargets = [-1.0]\n")
            .contains("accuracy.targets.0"));
    }
}
