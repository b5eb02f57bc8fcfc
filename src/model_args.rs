//! The model's parameters as command-line flags (`--sigma`, `--lambda`, …), shared by
//! `validate`, the three trainers and `train_all`, which passes them on to every stage.
//!
//! Every flag is optional: unset ones keep the scenario's (the paper's Table) value. The
//! flags name the paper's symbols.
//!
//! ```
//! use clap::Parser;
//! use shepherd_rl::model_args::ModelArgs;
//! use shepherd_rl::sim::ModelParams;
//!
//! #[derive(Parser)]
//! struct Cli {
//!     #[command(flatten)]
//!     model: ModelArgs,
//! }
//! let cli = Cli::try_parse_from(["x", "--sigma", "0.8", "--lambda", "3"]).unwrap();
//! let p = cli.model.apply(ModelParams::default()).unwrap();
//! assert_eq!((p.sigma, p.lambda, p.c), (0.8, 3.0, 20.0));
//! assert_eq!(cli.model.to_flags(), ["--sigma", "0.8", "--lambda", "3"]);
//! // Invalid values are refused with the field's name, never clamped.
//! let bad = Cli::try_parse_from(["x", "--sigma", "-1"]).unwrap();
//! assert!(bad.model.apply(ModelParams::default()).unwrap_err().to_string().contains("sigma"));
//! ```

use clap::Args;
use serde::{Deserialize, Serialize};

use crate::sim::{ModelParams, SimError};

/// Overrides of [`ModelParams`] (each `None`: keep the base value).
#[derive(Args, Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelArgs {
    /// Model: noise diffusion coefficient σ (default: the paper's 1).
    #[arg(long, allow_negative_numbers = true)]
    #[serde(default)]
    pub sigma: Option<f64>,
    /// Model: interaction length λ (default 2.5).
    #[arg(long, allow_negative_numbers = true)]
    #[serde(default)]
    pub lambda: Option<f64>,
    /// Model: kernel stiffness β (default 5).
    #[arg(long, allow_negative_numbers = true)]
    #[serde(default)]
    pub beta: Option<f64>,
    /// Model: interaction strength c (default 20).
    #[arg(long = "repulsion-c", allow_negative_numbers = true)]
    #[serde(default)]
    pub c: Option<f64>,
    /// Model: damping ζ (default 1).
    #[arg(long, allow_negative_numbers = true)]
    #[serde(default)]
    pub zeta: Option<f64>,
    /// Model: target speed bound V_max,T (default 1).
    #[arg(long, allow_negative_numbers = true)]
    #[serde(default)]
    pub v_max_t: Option<f64>,
    /// Model: herder speed bound V_max,H (default 5; the driving actions scale with it).
    #[arg(long, allow_negative_numbers = true)]
    #[serde(default)]
    pub v_max_h: Option<f64>,
    /// Model: goal-region radius ρ_G (default 5).
    #[arg(long, allow_negative_numbers = true)]
    #[serde(default)]
    pub rho_g: Option<f64>,
    /// Model: half-width of the square domain D = [−w, w]² that positions are clamped to
    /// (default 100: the paper's L = 100 read as the half-width). The paper's validation disc of
    /// radius L/2 suggests the other reading, L as D's side: `--domain-half-width 50`.
    #[arg(long, allow_negative_numbers = true)]
    #[serde(default)]
    pub domain_half_width: Option<f64>,
}

impl ModelArgs {
    /// The fields in flag order: (flag, value).
    fn fields(&self) -> [(&'static str, Option<f64>); 9] {
        [
            ("--sigma", self.sigma),
            ("--lambda", self.lambda),
            ("--beta", self.beta),
            ("--repulsion-c", self.c),
            ("--zeta", self.zeta),
            ("--v-max-t", self.v_max_t),
            ("--v-max-h", self.v_max_h),
            ("--rho-g", self.rho_g),
            ("--domain-half-width", self.domain_half_width),
        ]
    }

    /// `base` with every given override, checked by [`ModelParams::validate`] (a NaN,
    /// infinite, zero or negative value is an error naming its field).
    pub fn apply(&self, base: ModelParams) -> Result<ModelParams, SimError> {
        let mut p = base;
        let set = |slot: &mut f64, v: Option<f64>| {
            if let Some(v) = v {
                *slot = v;
            }
        };
        set(&mut p.sigma, self.sigma);
        set(&mut p.lambda, self.lambda);
        set(&mut p.beta, self.beta);
        set(&mut p.c, self.c);
        set(&mut p.zeta, self.zeta);
        set(&mut p.v_max_t, self.v_max_t);
        set(&mut p.v_max_h, self.v_max_h);
        set(&mut p.rho_g, self.rho_g);
        set(&mut p.l, self.domain_half_width);
        p.validate()?;
        Ok(p)
    }

    /// Whether no flag was given.
    pub fn is_empty(&self) -> bool {
        self.fields().iter().all(|(_, v)| v.is_none())
    }

    /// The flags that give these overrides again (for passing them on to another command).
    pub fn to_flags(&self) -> Vec<String> {
        self.fields()
            .iter()
            .filter_map(|(flag, v)| v.map(|v| [flag.to_string(), v.to_string()]))
            .flatten()
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        model: ModelArgs,
    }

    fn parse(argv: &[String]) -> ModelArgs {
        use clap::Parser;
        let mut v = vec!["x".to_string()];
        v.extend(argv.iter().cloned());
        Cli::try_parse_from(v).unwrap().model
    }

    #[test]
    fn bad_values_name_their_field() {
        for (flag, field) in [
            ("--sigma", "sigma"),
            ("--lambda", "lambda"),
            ("--repulsion-c", "c"),
            ("--v-max-h", "v_max_h"),
            ("--domain-half-width", "l"),
        ] {
            for bad in ["NaN", "inf", "-1", "0"] {
                let a = parse(&[flag.into(), bad.into()]);
                let e = a.apply(ModelParams::default()).unwrap_err().to_string();
                assert!(e.contains(field), "{flag} {bad}: {e}");
            }
        }
        let big_goal = parse(&["--rho-g".into(), "200".into()]);
        assert!(big_goal.apply(ModelParams::default()).is_err());
    }

    #[test]
    fn no_flag_is_the_identity() {
        let a = parse(&[]);
        assert!(a.is_empty() && a.to_flags().is_empty());
        assert_eq!(
            a.apply(ModelParams::default()).unwrap(),
            ModelParams::default()
        );
    }

    proptest! {
        /// The flags written by `to_flags` parse back to the same overrides, bit for bit.
        #[test]
        fn flags_round_trip(
            sigma in proptest::option::of(1e-3f64..10.0),
            lambda in proptest::option::of(1e-3f64..10.0),
            c in proptest::option::of(1e-3f64..100.0),
            v_max_t in proptest::option::of(1e-3f64..10.0),
            domain_half_width in proptest::option::of(5.5f64..500.0),
        ) {
            let a = ModelArgs { sigma, lambda, c, v_max_t, domain_half_width, ..ModelArgs::default() };
            let b = parse(&a.to_flags());
            prop_assert_eq!(&a, &b);
            let p = b.apply(ModelParams::default()).unwrap();
            prop_assert_eq!(p.sigma, sigma.unwrap_or(1.0));
            prop_assert_eq!(p.c, c.unwrap_or(20.0));
            prop_assert_eq!(p.l, domain_half_width.unwrap_or(100.0));
        }
    }
}
