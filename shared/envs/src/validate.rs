//! Checks of environment parameters (from configs, so from outside): each names the parameter
//! and the bad value, for the config layer to prefix with `env.`.

pub(crate) fn finite(name: &str, values: &[f32]) -> Result<(), String> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(format!("{name}: {v} is not a finite number")),
        None => Ok(()),
    }
}

pub(crate) fn positive(name: &str, v: f32) -> Result<(), String> {
    finite(name, &[v])?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(format!("{name}: must be > 0, got {v}"))
    }
}

pub(crate) fn non_negative(name: &str, v: f32) -> Result<(), String> {
    finite(name, &[v])?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(format!("{name}: must be >= 0, got {v}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_check_names_the_parameter_and_the_bad_value() {
        assert_eq!(
            finite("start", &[0.0, f32::NAN]).unwrap_err(),
            "start: NaN is not a finite number"
        );
        assert_eq!(positive("dt", 0.0).unwrap_err(), "dt: must be > 0, got 0");
        assert_eq!(
            non_negative("noise", -1.0).unwrap_err(),
            "noise: must be >= 0, got -1"
        );
        assert!(positive("dt", f32::INFINITY).is_err());
        assert!(positive("dt", 0.01).is_ok() && non_negative("noise", 0.0).is_ok());
    }
}
