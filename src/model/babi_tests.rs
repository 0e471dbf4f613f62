//! The bAbI model: its gradient against central finite differences in every form (code, paper,
//! Independent, bag of words), and the position encoding's formula.

use super::*;
use crate::babi::data::{BabiData, BabiDataConfig};
use crate::babi::loader::{TaskFile, parse};
use crate::nn::Tape;
use rand::SeedableRng;
use rand::rngs::SmallRng;

const STORY: &str = "1 Mary moved to the bathroom.\n2 John went to the hallway.\n\
3 Where is Mary?\tbathroom\t1\n4 Daniel went back to the hallway.\n\
5 Where is Daniel?\thallway\t4\n1 Sandra travelled to the office.\n\
2 Where is Sandra?\toffice\t1\n";

fn tiny_data() -> BabiData {
    let f = TaskFile {
        path: "mem".into(),
        stories: parse(STORY).expect("valid story"),
        hash: 0,
    };
    let cfg = BabiDataConfig {
        valid_fraction: 0.0,
        ..BabiDataConfig::default()
    };
    BabiData::from_files(&cfg, &[(1, f.clone())], &[(1, f)])
}

fn loss_of(model: &BabiModel, params: &Params, batch: &Batch, tape: &mut Tape) -> (f64, Vec<Mat>) {
    let mut scratch = BabiScratch::default();
    tape.zero_param_grads();
    let mut g = tape.graph(params);
    let out = model.forward(&mut g, batch, &mut scratch);
    let l = g.value(out.loss)[(0, 0)] as f64;
    g.backward(out.loss);
    (l, tape.param_grads().to_vec())
}

fn check(cfg: BabiModelConfig) {
    let data = tiny_data();
    let mut rng = SmallRng::seed_from_u64(5);
    let model = BabiModel::new(cfg, data.vocab.len(), data.max_words, &mut rng);
    let mut batch = Batch::default();
    batch.fill(&data, data.train.iter());
    assert_eq!(batch.n_questions(), 3);
    assert_eq!(batch.n_agents(), 2 + 3 + 1);
    let mut tape = Tape::new();
    let mut params = model.params.clone();
    let (_, analytic) = loss_of(&model, &params, &batch, &mut tape);
    let eps = 1e-3f32;
    let mut checked = 0;
    for (p, grad) in analytic.iter().enumerate() {
        for k in 0..params.values()[p].len() {
            let orig = params.values()[p].as_slice()[k];
            params.values_mut()[p].as_mut_slice()[k] = orig + eps;
            let (lp, _) = loss_of(&model, &params, &batch, &mut tape);
            params.values_mut()[p].as_mut_slice()[k] = orig - eps;
            let (lm, _) = loss_of(&model, &params, &batch, &mut tape);
            params.values_mut()[p].as_mut_slice()[k] = orig;
            let numeric = (lp - lm) / (2.0 * eps as f64);
            let a = grad.as_slice()[k] as f64;
            let err = (a - numeric).abs() / (1.0 + a.abs().max(numeric.abs()));
            assert!(
                err < 1e-2,
                "{}[{k}]: analytic {a} vs numeric {numeric}",
                params.names()[p]
            );
            checked += (a != 0.0) as usize;
        }
    }
    assert!(checked > 50, "only {checked} nonzero gradients");
    // The nil word never enters a bag: its embeddings get no gradient and stay zero.
    for t in [model.lut_q, model.lut_s] {
        assert!(analytic[t.0].column(0).iter().all(|&x| x == 0.0));
        assert!(model.params.get(t).column(0).iter().all(|&x| x == 0.0));
    }
}

fn small() -> BabiModelConfig {
    BabiModelConfig {
        hidden: 6,
        init_std: 0.5,
        ..BabiModelConfig::default()
    }
}

#[test]
fn gradient_of_the_code_model_matches_finite_differences() {
    check(small());
}

#[test]
fn gradient_of_the_paper_model_matches_finite_differences() {
    check(BabiModelConfig {
        hops: 2,
        question: QuestionInput::Broadcast,
        ..small()
    });
}

#[test]
fn gradient_of_the_independent_baseline_and_bag_of_words_match() {
    check(BabiModelConfig {
        comm: false,
        ..small()
    });
    check(BabiModelConfig {
        comm: false,
        question: QuestionInput::Broadcast,
        position_encoding: false,
        skip: false,
        ..small()
    });
}

#[test]
fn position_encoding_is_the_codes_formula() {
    let l = position_encoding(2, 2);
    // 1 + 4 (k - 1.5)(j - 1.5) / 4 for k, j in {1, 2}.
    assert_eq!(l[(0, 0)], 1.25);
    assert_eq!(l[(0, 1)], 0.75);
    assert_eq!(l[(1, 0)], 0.75);
    assert_eq!(l[(1, 1)], 1.25);
    let l = position_encoding(100, 12);
    let want = 1.0 + 4.0 * (37.0 - 50.5) * (5.0 - 6.5) / 1200.0;
    assert!((l[(36, 4)] - want).abs() < 1e-6);
}
