//! Non-finite values stop where they appear: a model output or a scaled result holding a NaN
//! or an infinity is an error naming the stage, never `null` in a result file.

use unicorrn_model::Correspondences;

use crate::PipelineError;

/// `out` when every predicted coordinate and confidence is finite.
///
/// # Errors
/// [`PipelineError::NonFinite`] naming `stage` and the first bad query row.
pub(crate) fn model_output(
    out: Correspondences,
    stage: &'static str,
) -> Result<Correspondences, PipelineError> {
    let corr = (0..out.corr.rows()).find(|&i| out.corr.row(i).iter().any(|v| !v.is_finite()));
    if let Some(index) = corr {
        return Err(PipelineError::NonFinite {
            stage,
            what: "match",
            index,
        });
    }
    if let Some(index) = out.info.iter().position(|c| !c.is_finite()) {
        return Err(PipelineError::NonFinite {
            stage,
            what: "confidence",
            index,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use unicorrn_tensor::Mat;

    fn out(corr: Vec<f32>, info: Vec<f32>) -> Correspondences {
        let rows = info.len();
        Correspondences {
            corr: Mat::from_vec(corr, rows, 2).expect("shape"),
            info,
        }
    }

    #[test]
    fn the_first_bad_row_and_the_stage_are_named() {
        assert!(model_output(out(vec![0.1, 0.2, 0.3, 0.4], vec![1.0, 2.0]), "s").is_ok());
        let e = model_output(
            out(vec![0.1, 0.2, f32::NAN, 0.4], vec![1.0, 2.0]),
            "the model",
        )
        .expect_err("NaN match");
        assert_eq!(
            e,
            PipelineError::NonFinite {
                stage: "the model",
                what: "match",
                index: 1
            }
        );
        assert_eq!(e.to_string(), "the model: match 1 is NaN or infinite");
        let e = model_output(out(vec![0.0; 4], vec![f32::INFINITY, 2.0]), "the model")
            .expect_err("infinite confidence");
        assert!(matches!(
            e,
            PipelineError::NonFinite {
                what: "confidence",
                index: 0,
                ..
            }
        ));
    }
}
