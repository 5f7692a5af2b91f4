//! Per-cycle run traces as CSV: one [`TraceRow`] per recorded control cycle.
//!
//! Numbers are written with Rust's `{}` formatting of `f64`, which is the
//! shortest representation that parses back to the same bits, so a trace
//! read with [`read_trace`] reproduces the recorded values exactly (NaN and
//! infinities included, as `NaN`, `inf`, `-inf`).

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Errors writing or reading a trace file.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The file could not be created, written, opened or read.
    #[error("trace {path}: {source}")]
    Io {
        /// The trace file.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The header row is missing or does not match [`TraceRow::HEADER`].
    #[error("trace {path}: bad header: expected `{expected}`, found `{found}`")]
    Header {
        /// The trace file.
        path: PathBuf,
        /// The expected header line.
        expected: String,
        /// The header line found.
        found: String,
    },
    /// A data row has the wrong number of fields or a field does not parse.
    #[error("trace {path}:{line}: {message}")]
    Row {
        /// The trace file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

macro_rules! trace_row {
    ($( $(#[$doc:meta])* $f:ident ),* $(,)?) => {
        /// One recorded control cycle. Angles in degrees, rates in deg/s,
        /// torques in N·m, tensions in N.
        #[derive(Debug, Clone, Copy, Default, PartialEq)]
        pub struct TraceRow {
            $( $(#[$doc])* pub $f: f64, )*
            /// Health flag bits ([`shared_types`] `FLAG_*`), ORed over the chain.
            pub flags: u32,
        }

        /// Number of numeric (`f64`) columns: all but `flags`.
        pub const N_VALUES: usize = [$(stringify!($f),)*].len();

        impl TraceRow {
            /// CSV column names, in order.
            pub const HEADER: &'static [&'static str] = &[$(stringify!($f),)* "flags"];

            /// The numeric columns in order (everything except `flags`).
            pub fn values(&self) -> [f64; N_VALUES] {
                [$(self.$f,)*]
            }

            fn write_csv<W: Write>(&self, w: &mut W) -> std::io::Result<()> {
                $( write!(w, "{},", self.$f)?; )*
                writeln!(w, "{}", self.flags)
            }

            /// One row from a CSV line as `write_csv` writes it.
            pub fn parse_csv(line: &str) -> Result<Self, String> {
                let mut it = line.split(',');
                let mut field = |name: &str| {
                    it.next()
                        .map(str::trim)
                        .ok_or_else(|| format!("missing column `{name}`"))
                };
                $(
                    let s = field(stringify!($f))?;
                    let $f: f64 = s
                        .parse()
                        .map_err(|_| format!("column `{}`: `{}` is not a number", stringify!($f), s))?;
                )*
                let s = field("flags")?;
                let flags: u32 = s
                    .parse()
                    .map_err(|_| format!("column `flags`: `{s}` is not an unsigned integer"))?;
                if it.next().is_some() {
                    return Err(format!("more than {} columns", Self::HEADER.len()));
                }
                Ok(TraceRow { $($f,)* flags })
            }
        }
    };
}

trace_row! {
    /// Time since the start of the run, s.
    t_s,
    /// Desired attitude α (about X), deg.
    alpha_d_deg,
    /// Desired attitude β (about Y), deg.
    beta_d_deg,
    /// Desired attitude γ (about Z), deg.
    gamma_d_deg,
    /// True attitude α of {P} relative to {O}, deg.
    alpha_deg,
    /// True attitude β of {P} relative to {O}, deg.
    beta_deg,
    /// True attitude γ of {P} relative to {O}, deg.
    gamma_deg,
    /// Estimated α, deg.
    alpha_est_deg,
    /// Estimated β, deg.
    beta_est_deg,
    /// Estimated γ, deg.
    gamma_est_deg,
    /// True body rate about x, deg/s.
    wx_dps,
    /// True body rate about y, deg/s.
    wy_dps,
    /// True body rate about z, deg/s.
    wz_dps,
    /// Controller torque command about x in {P}, N·m.
    mx_nm,
    /// Controller torque command about y in {P}, N·m.
    my_nm,
    /// Controller torque command about z in {P}, N·m.
    mz_nm,
    /// Applied tension of cable 1, N.
    t1_n,
    /// Applied tension of cable 2, N.
    t2_n,
    /// Applied tension of cable 3, N.
    t3_n,
    /// Applied tension of cable 4, N.
    t4_n,
    /// Wave disturbance torque about x, N·m.
    mex_nm,
    /// Wave disturbance torque about y, N·m.
    mey_nm,
    /// Wave disturbance torque about z, N·m.
    mez_nm,
    /// Camera attitude α in the world frame {S}, deg.
    cam_alpha_s_deg,
    /// Camera attitude β in the world frame {S}, deg.
    cam_beta_s_deg,
    /// Camera attitude γ in the world frame {S}, deg.
    cam_gamma_s_deg,
    /// Catamaran roll, deg.
    cat_roll_deg,
    /// Catamaran pitch, deg.
    cat_pitch_deg,
    /// Catamaran yaw (heading), deg.
    cat_yaw_deg,
    /// Estimated catamaran roll, deg.
    cat_roll_est_deg,
    /// Estimated catamaran pitch, deg.
    cat_pitch_est_deg,
    /// Estimated catamaran yaw, deg.
    cat_yaw_est_deg,
    /// Carrier gyro bias about x of {O}, simulated, deg/s.
    bgo_x_dps,
    /// Carrier gyro bias about y of {O}, simulated, deg/s.
    bgo_y_dps,
    /// Carrier gyro bias about z of {O}, simulated, deg/s.
    bgo_z_dps,
    /// Carrier gyro bias about x of {O}, estimated, deg/s.
    bgo_x_est_dps,
    /// Carrier gyro bias about y of {O}, estimated, deg/s.
    bgo_y_est_dps,
    /// Carrier gyro bias about z of {O}, estimated, deg/s.
    bgo_z_est_dps,
    /// Platform gyro bias about x of {P}, simulated, deg/s.
    bgp_x_dps,
    /// Platform gyro bias about y of {P}, simulated, deg/s.
    bgp_y_dps,
    /// Platform gyro bias about z of {P}, simulated, deg/s.
    bgp_z_dps,
    /// Platform gyro bias about x of {P}, estimated, deg/s.
    bgp_x_est_dps,
    /// Platform gyro bias about y of {P}, estimated, deg/s.
    bgp_y_est_dps,
    /// Platform gyro bias about z of {P}, estimated, deg/s.
    bgp_z_est_dps,
    /// Accelerometer bias difference b_ap − Rᵀ b_ao along x of {P}, simulated, m/s².
    dab_x_mps2,
    /// Accelerometer bias difference along y of {P}, simulated, m/s².
    dab_y_mps2,
    /// Accelerometer bias difference along x of {P}, estimated, m/s².
    dab_x_est_mps2,
    /// Accelerometer bias difference along y of {P}, estimated, m/s².
    dab_y_est_mps2,
    /// The sensors the estimator leaves out this cycle (`EstState::sensor_faults`
    /// bits: 0 gyro_p, 1 accel_p, 2 gyro_o, 3 accel_o, 4-7 encoders,
    /// 8 heading, 9 the gyros disagree), as a number.
    sensor_faults,
    /// Sensor faults found since the start (`EstState::sensor_fault_count`).
    sensor_fault_count,
}

impl TraceRow {
    /// Desired attitude [α, β, γ], deg.
    pub fn desired(&self) -> [f64; 3] {
        [self.alpha_d_deg, self.beta_d_deg, self.gamma_d_deg]
    }
    /// True attitude of {P} in {O} [α, β, γ], deg.
    pub fn actual(&self) -> [f64; 3] {
        [self.alpha_deg, self.beta_deg, self.gamma_deg]
    }
    /// Estimated attitude [α, β, γ], deg.
    pub fn estimate(&self) -> [f64; 3] {
        [self.alpha_est_deg, self.beta_est_deg, self.gamma_est_deg]
    }
    /// True body rate, deg/s.
    pub fn rate(&self) -> [f64; 3] {
        [self.wx_dps, self.wy_dps, self.wz_dps]
    }
    /// Controller torque command in {P}, N·m.
    pub fn torque(&self) -> [f64; 3] {
        [self.mx_nm, self.my_nm, self.mz_nm]
    }
    /// Applied cable tensions, N.
    pub fn tensions(&self) -> [f64; 4] {
        [self.t1_n, self.t2_n, self.t3_n, self.t4_n]
    }
    /// Wave disturbance torque, N·m.
    pub fn disturbance(&self) -> [f64; 3] {
        [self.mex_nm, self.mey_nm, self.mez_nm]
    }
    /// Camera attitude in the world frame {S}, deg.
    pub fn camera_world(&self) -> [f64; 3] {
        [
            self.cam_alpha_s_deg,
            self.cam_beta_s_deg,
            self.cam_gamma_s_deg,
        ]
    }
    /// The CSV header line (without newline).
    pub fn header_line() -> String {
        Self::HEADER.join(",")
    }
}

/// Buffered CSV trace writer. Call [`TraceWriter::finish`] to flush and
/// surface write errors (dropping it flushes too, but silently).
pub struct TraceWriter {
    path: PathBuf,
    out: BufWriter<File>,
    rows: u64,
}

impl TraceWriter {
    /// Create (truncate) the trace file and write the header row.
    pub fn create(path: &Path) -> Result<Self, TraceError> {
        let io = |source| TraceError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::create(path).map_err(io)?;
        let mut out = BufWriter::with_capacity(1 << 16, file);
        writeln!(out, "{}", TraceRow::header_line()).map_err(io)?;
        Ok(TraceWriter {
            path: path.to_path_buf(),
            out,
            rows: 0,
        })
    }

    /// Open an existing trace to append rows (a restarted recorder): a last
    /// line cut short by the death of the earlier writer is dropped. A
    /// missing or empty file is [`Self::create`]d.
    pub fn append_or_create(path: &Path) -> Result<Self, TraceError> {
        let io = |source| TraceError::Io {
            path: path.to_path_buf(),
            source,
        };
        let text = match std::fs::read(path) {
            Ok(t) if !t.is_empty() => t,
            _ => return Self::create(path),
        };
        let keep = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        if keep == 0 {
            return Self::create(path);
        }
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io)?;
        file.set_len(keep as u64).map_err(io)?;
        let mut file = file;
        use std::io::Seek;
        file.seek(std::io::SeekFrom::End(0)).map_err(io)?;
        let rows = text[..keep].iter().filter(|&&b| b == b'\n').count() as u64;
        Ok(TraceWriter {
            path: path.to_path_buf(),
            out: BufWriter::with_capacity(1 << 16, file),
            rows: rows.saturating_sub(1),
        })
    }

    /// Append one row.
    pub fn push(&mut self, row: &TraceRow) -> Result<(), TraceError> {
        row.write_csv(&mut self.out)
            .map_err(|source| TraceError::Io {
                path: self.path.clone(),
                source,
            })?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The file is now known as `path` (it was renamed).
    pub fn set_path(&mut self, path: &Path) {
        self.path = path.to_path_buf();
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flush everything to the file and report the number of rows written.
    pub fn finish(mut self) -> Result<u64, TraceError> {
        let io = |source| TraceError::Io {
            path: self.path.clone(),
            source,
        };
        self.out.flush().map_err(io)?;
        self.out.get_ref().sync_data().map_err(io)?;
        Ok(self.rows)
    }
}

/// Read a trace written by [`TraceWriter`]. Blank lines are skipped.
pub fn read_trace(path: &Path) -> Result<Vec<TraceRow>, TraceError> {
    let io = |source| TraceError::Io {
        path: path.to_path_buf(),
        source,
    };
    let reader = BufReader::new(File::open(path).map_err(io)?);
    let mut lines = reader.lines();
    let expected = TraceRow::header_line();
    let header = match lines.next() {
        Some(l) => l.map_err(io)?,
        None => String::new(),
    };
    if header.trim_end() != expected {
        return Err(TraceError::Header {
            path: path.to_path_buf(),
            expected,
            found: header,
        });
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let line = line.map_err(io)?;
        if line.trim().is_empty() {
            continue;
        }
        let row = TraceRow::parse_csv(&line).map_err(|message| TraceError::Row {
            path: path.to_path_buf(),
            line: i + 2,
            message,
        })?;
        rows.push(row);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("stillwater-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    /// A deterministic row with awkward values in every column.
    fn row(k: u64) -> TraceRow {
        let mut r = TraceRow {
            flags: (k as u32).wrapping_mul(2654435761),
            ..Default::default()
        };
        // xorshift bits → arbitrary finite doubles of many magnitudes
        let mut s = k.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let v = f64::from_bits(s);
            if v.is_finite() {
                v
            } else {
                (s >> 11) as f64 * 1e-3
            }
        };
        r.t_s = k as f64 * 0.001;
        r.alpha_d_deg = next();
        r.beta_d_deg = -0.0;
        r.gamma_d_deg = 5e-324; // smallest subnormal
        r.alpha_deg = 0.1 + 0.2;
        r.beta_deg = next();
        r.gamma_deg = f64::MAX;
        r.alpha_est_deg = next();
        r.beta_est_deg = f64::NAN;
        r.gamma_est_deg = f64::NEG_INFINITY;
        r.wx_dps = next();
        r.wy_dps = next();
        r.wz_dps = next();
        r.mx_nm = next();
        r.my_nm = next();
        r.mz_nm = next();
        r.t1_n = next();
        r.t2_n = next();
        r.t3_n = next();
        r.t4_n = next();
        r.mex_nm = next();
        r.mey_nm = next();
        r.mez_nm = next();
        r.cam_alpha_s_deg = next();
        r.cam_beta_s_deg = next();
        r.cam_gamma_s_deg = next();
        r.cat_roll_deg = next();
        r.cat_pitch_deg = next();
        r
    }

    #[test]
    fn header_order_is_the_contract() {
        let expected = "t_s,alpha_d_deg,beta_d_deg,gamma_d_deg,alpha_deg,beta_deg,gamma_deg,\
alpha_est_deg,beta_est_deg,gamma_est_deg,wx_dps,wy_dps,wz_dps,mx_nm,my_nm,mz_nm,\
t1_n,t2_n,t3_n,t4_n,mex_nm,mey_nm,mez_nm,cam_alpha_s_deg,cam_beta_s_deg,cam_gamma_s_deg,\
cat_roll_deg,cat_pitch_deg,cat_yaw_deg,cat_roll_est_deg,cat_pitch_est_deg,cat_yaw_est_deg,\
bgo_x_dps,bgo_y_dps,bgo_z_dps,bgo_x_est_dps,bgo_y_est_dps,bgo_z_est_dps,\
bgp_x_dps,bgp_y_dps,bgp_z_dps,bgp_x_est_dps,bgp_y_est_dps,bgp_z_est_dps,\
dab_x_mps2,dab_y_mps2,dab_x_est_mps2,dab_y_est_mps2,sensor_faults,sensor_fault_count,flags";
        assert_eq!(TraceRow::header_line(), expected);
    }

    #[test]
    fn round_trip_is_bit_faithful() {
        let path = tmp("roundtrip.csv");
        let mut w = TraceWriter::create(&path).unwrap();
        let rows: Vec<TraceRow> = (0..500).map(row).collect();
        for r in &rows {
            w.push(r).unwrap();
        }
        assert_eq!(w.finish().unwrap(), 500);
        let back = read_trace(&path).unwrap();
        assert_eq!(back.len(), rows.len());
        for (a, b) in rows.iter().zip(&back) {
            let (va, vb) = (a.values(), b.values());
            for (i, (x, y)) in va.iter().zip(&vb).enumerate() {
                assert!(
                    x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
                    "column {} : {x:?} vs {y:?}",
                    TraceRow::HEADER[i]
                );
            }
            assert_eq!(a.flags, b.flags);
        }
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn bad_files_are_rejected_with_location() {
        let path = tmp("bad.csv");
        std::fs::write(&path, "t_s,alpha\n1,2\n").unwrap();
        assert!(matches!(read_trace(&path), Err(TraceError::Header { .. })));

        let good = {
            let mut s = Vec::new();
            row(3).write_csv(&mut s).unwrap();
            String::from_utf8(s).unwrap()
        };
        let text = format!("{}\n{good}{}\n", TraceRow::header_line(), "1,2,3");
        std::fs::write(&path, text).unwrap();
        match read_trace(&path) {
            Err(TraceError::Row { line, .. }) => assert_eq!(line, 3),
            other => panic!("unexpected {other:?}"),
        }

        let bad_num = good.replacen(',', ",x", 1);
        std::fs::write(&path, format!("{}\n{bad_num}", TraceRow::header_line())).unwrap();
        let e = read_trace(&path).unwrap_err();
        assert!(e.to_string().contains("alpha_d_deg"), "{e}");

        assert!(matches!(
            read_trace(&tmp("does-not-exist.csv")),
            Err(TraceError::Io { .. })
        ));
        std::fs::remove_file(&path).ok();
    }
}
