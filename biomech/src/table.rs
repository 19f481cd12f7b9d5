//! CSV tables of the stages' outputs (kinematics, residuals, plates, curves), written
//! and read through the `csv` crate: a header row, then one record per row; fields are
//! quoted only where they must be.

/// A CSV text of `header` and `rows` (every row as long as the header).
pub fn write_csv<I, R>(header: &[String], rows: I) -> String
where
    I: IntoIterator<Item = R>,
    R: IntoIterator<Item = String>,
{
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(header).expect("in-memory CSV");
    for r in rows {
        w.write_record(r.into_iter().collect::<Vec<_>>())
            .expect("in-memory CSV");
    }
    String::from_utf8(w.into_inner().expect("in-memory CSV")).expect("UTF-8 fields")
}

/// A number as the tables print it: `digits` decimals, an empty field when not finite.
pub fn num(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        String::new()
    }
}

/// A CSV text read back: its header and its numeric rows (an empty or unparsable cell is
/// NaN). An error names the line whose cell count differs from the header's.
pub fn read_numeric_csv(text: &str) -> Result<(Vec<String>, Vec<Vec<f64>>), String> {
    let mut r = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(text.as_bytes());
    let header: Vec<String> = r
        .headers()
        .map_err(|e| e.to_string())?
        .iter()
        .map(String::from)
        .collect();
    if header.is_empty() || header.iter().all(|h| h.is_empty()) {
        return Err("empty table".into());
    }
    let mut rows = Vec::new();
    for rec in r.records() {
        let rec = rec.map_err(|e| e.to_string())?;
        if rec.iter().all(|c| c.is_empty()) {
            continue;
        }
        if rec.len() != header.len() {
            let line = rec.position().map_or(0, |p| p.line());
            return Err(format!(
                "line {line}: {} cells for {} columns",
                rec.len(),
                header.len()
            ));
        }
        rows.push(rec.iter().map(|c| c.parse().unwrap_or(f64::NAN)).collect());
    }
    Ok((header, rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_tables_read_back_and_quote_where_needed() {
        let text = write_csv(
            &["time_s".into(), "a,b".into()],
            [
                vec!["0.0".into(), num(1.5, 3)],
                vec!["0.1".into(), num(f64::NAN, 3)],
            ],
        );
        assert_eq!(text, "time_s,\"a,b\"\n0.0,1.500\n0.1,\n");
        let (h, rows) = read_numeric_csv(&text).unwrap();
        assert_eq!(h, ["time_s", "a,b"]);
        assert_eq!(rows[0], [0.0, 1.5]);
        assert!(rows[1][1].is_nan());
        let e = read_numeric_csv("x,y\n1,2,3\n").unwrap_err();
        assert!(
            e.contains("line 2") && e.contains("3 cells for 2 columns"),
            "{e}"
        );
        assert!(read_numeric_csv("").is_err());
    }
}
