"""Flight logs of ch. 4 and Appendix A.1: the tidy log schema, its validation, Vicon dropout
repair and body rates from Euler angles.

A log is a tidy table sampled at the Vicon rate (100 Hz, ch. 1.3): time ``t`` [s],
positions ``x, y, z`` [m], Euler angles ``phi, theta, psi`` [rad] and the sticks
``S_phi, S_theta, S_col, S_psi`` in the report's +-100 units (Table 1.1). Nothing passed in
is modified; every rejection names the column, the row and the fix.

`body_rate_frame` is the tidy input of the output-error fit (`quadmodel.identification.sysid`):
a validated, repaired log with the body rates added. `LogError` is the one error of logs and
their fits; `sysid`, `blackbox` and `experiments` raise it too.
"""

from __future__ import annotations

import gzip
import io
import re
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import signal

from quadmodel.errors import QuadmodelError

__all__ = ["LOG_COLUMNS", "ANGLES", "STICKS", "RATE_HZ", "AXIS_STICK", "LogError",
           "KINDS", "SUFFIX_KIND",
           "validate_log", "sniff", "load_log", "find_dropouts", "repair_dropouts", "body_rates",
           "body_rate_frame"]

LOG_COLUMNS = ("t", "x", "y", "z", "phi", "theta", "psi", "S_phi", "S_theta", "S_col", "S_psi")
ANGLES = ("phi", "theta", "psi")
STICKS = ("S_phi", "S_theta", "S_col", "S_psi")
RATE_HZ = 100.0

#: Axis -> (stick column, body-rate column) of a Vicon log: eq. 4.1 maps the stick to the
#: body rate about the same axis.
AXIS_STICK = {"roll": ("S_phi", "w_phi"), "pitch": ("S_theta", "w_theta"),
              "yaw": ("S_psi", "w_psi")}


class LogError(QuadmodelError):
    """A flight log that cannot be used as it is; the message says what to fix."""


# --- 1. load and validate ------------------------------------------------------------------

def validate_log(log: pd.DataFrame, rate: float = RATE_HZ, rate_tolerance: float = 0.05,
                 min_samples: int = 200) -> pd.DataFrame:
    """A validated copy of `log` (index reset, float columns).

    Rejects: missing columns (naming a column that differs only in case, or a header split
    by ';'); non-numeric, NaN or infinite values; duplicated or decreasing time; time in
    ms or us; sampling intervals off ``1/rate`` by more than `rate_tolerance` (relative);
    angles that look like degrees (beyond 2 pi, or roll or pitch beyond pi/2) or yaw
    outside +-pi; sticks outside +-100 (PWM named) or all within +-1; fewer than
    `min_samples` samples. Each message names the column, the row and the fix.
    """
    if not isinstance(log, pd.DataFrame):
        raise LogError(f"a log must be a pandas DataFrame, got {type(log).__name__}")
    missing = [c for c in LOG_COLUMNS if c not in log.columns]
    if missing:
        near = {c: [k for k in log.columns if str(k).lower() == c.lower()] for c in missing}
        hint = "; ".join(f"{c!r} (found {v[0]!r}: rename it)" for c, v in near.items() if v)
        seps = [sep for sep in (";", "\t", "|") if any(sep in str(k) for k in log.columns)]
        if len(log.columns) == 1 and seps:
            hint = (f"the header is one column separated by {seps[0]!r}: write the CSV with "
                    "commas")
        raise LogError(f"log is missing column(s) {missing}; expected {list(LOG_COLUMNS)}"
                       + (f"; {hint}" if hint else ""))
    out = log.loc[:, list(LOG_COLUMNS)].reset_index(drop=True).copy()
    for c in LOG_COLUMNS:
        values = pd.to_numeric(out[c], errors="coerce")
        bad = values.isna() & out[c].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise LogError(f"column {c!r}, row {row}: {out[c].iloc[row]!r} is not a number")
        arr = values.to_numpy(dtype=float)
        nonfinite = ~np.isfinite(arr)
        if nonfinite.any():
            row = int(np.flatnonzero(nonfinite)[0])
            raise LogError(f"column {c!r}, row {row}: {arr[row]} is not finite; drop or "
                           "interpolate that sample")
        out[c] = arr
    if len(out) < min_samples:
        raise LogError(f"log has {len(out)} samples; at least {min_samples} "
                       f"({min_samples / rate:.1f} s at {rate:g} Hz) are needed")
    dt = np.diff(out["t"].to_numpy())
    if np.any(dt == 0):
        row = int(np.flatnonzero(dt == 0)[0]) + 1
        raise LogError(f"column 't', row {row}: duplicated time {out['t'].iloc[row]}; "
                       "drop the repeated sample")
    if np.any(dt < 0):
        row = int(np.flatnonzero(dt < 0)[0]) + 1
        raise LogError(f"column 't', row {row}: time decreases; sort the log by time")
    _check_time_unit(dt, rate, rate_tolerance)
    off = np.abs(dt * rate - 1.0) > rate_tolerance
    if np.any(off):
        row = int(np.flatnonzero(off)[0]) + 1
        raise LogError(f"column 't', row {row}: sampling interval {dt[row - 1]:.4g} s, "
                       f"expected {1 / rate:g} s (+-{rate_tolerance:.0%}); resample to "
                       f"{rate:g} Hz")
    _check_angle_unit(out)
    _check_stick_unit(out)
    return out


def _check_time_unit(dt: np.ndarray, rate: float, tolerance: float) -> None:
    """Refuse a time column in ms or us (a median step of 1000 or 1e6 times ``1/rate``) or
    sampled at another rate, before the row-by-row interval check would say "resample"."""
    step = float(np.median(dt))
    for unit, factor in (("milliseconds", 1e3), ("microseconds", 1e6)):
        if abs(step * rate / factor - 1.0) <= tolerance:
            raise LogError(f"column 't': samples are {step:g} apart, {factor:g} times the "
                           f"{1 / rate:g} s of {rate:g} Hz: the time is in {unit}; divide t "
                           f"by {factor:g} to get seconds")
    if abs(step * rate - 1.0) > tolerance:
        raise LogError(f"column 't': median sampling interval {step:.4g} s ({1 / step:.4g} "
                       f"Hz), expected {1 / rate:g} s ({rate:g} Hz, the Vicon rate); resample "
                       f"the log to {rate:g} Hz")


def _check_angle_unit(log: pd.DataFrame) -> None:
    """Angles in degrees: beyond 2 pi in any column, or beyond pi/2 in roll or pitch, which
    a hovering vehicle never reaches (pitch is within +-pi/2 by the Z-Y-X convention, ch.
    3). Smaller angles in degrees pass here; `excitation.check_units` catches them by the
    rate they imply."""
    fix = "convert phi, theta and psi with numpy.radians"
    for c in ANGLES:
        a = np.abs(log[c].to_numpy())
        _check_spikes(log[c].to_numpy(), c, np.pi if c == "psi" else np.pi / 2, "rad")
        row = int(np.argmax(a))
        if a[row] > 2 * np.pi + 1e-9:
            raise LogError(f"column {c!r}: values up to {a[row]:.1f} look like degrees; {fix}")
        if c != "psi" and a[row] > np.pi / 2 + 1e-6:
            raise LogError(f"column {c!r}, row {row}: {log[c].iloc[row]:.3f} rad "
                           f"({np.degrees(log[c].iloc[row]):.0f} deg) is beyond the +-90 deg "
                           f"a hovering vehicle can reach: the angles look like degrees; {fix}")
        if a[row] > np.pi + 1e-6:
            row = int(np.argmax(a > np.pi + 1e-6))
            raise LogError(f"column {c!r}, row {row}: {log[c].iloc[row]:.3f} rad is outside "
                           "+-pi; if yaw is in radians wrap it with (psi + pi) % (2 pi) - pi, "
                           f"if the angles are in degrees {fix}")


def _check_spikes(v: np.ndarray, column: str, limit: float, unit: str) -> None:
    """Refuse non-physical single samples of column `column`: beyond twice the physical
    `limit` while both neighbours are within it. A log in another unit leaves the range in
    runs (at 100 Hz a flown signal moves little per sample), so it is left to the unit
    checks; a spike is a logging or transfer fault of one sample."""
    a = np.abs(v)
    out = a > limit
    spike = (a > 2.0 * limit) & ~np.r_[False, out[:-1]] & ~np.r_[out[1:], False]
    if not spike.any() or (out & ~spike).any():
        return
    rows = np.flatnonzero(spike)
    row = int(rows[0])
    near = ", ".join(f"{v[k]:.4g}" for k in (row - 1, row + 1) if 0 <= k < len(v))
    more = "" if len(rows) == 1 else f" ({len(rows)} such samples, the first here)"
    raise LogError(f"column {column!r}, row {row}: {v[row]:.4g} {unit} is a non-physical "
                   f"single sample{more}, beyond +-{limit:.3g} {unit} between neighbours "
                   f"within it ({near} {unit}); drop or interpolate it")


def _check_stick_unit(log: pd.DataFrame) -> None:
    """Sticks outside +-100 (PWM pulse widths named as such), or sticks that all stay within
    +-1: normalised units, which would make b0 100 times too large."""
    for c in STICKS:
        v = log[c].to_numpy()
        a = np.abs(v)
        if a.max() > 100.0 + 1e-9:
            row = int(np.argmax(a > 100.0 + 1e-9))
            pwm = v.min() >= 800.0 and v.max() <= 2200.0
            raise LogError(f"column {c!r}, row {row}: {log[c].iloc[row]:g} is outside the "
                           "stick range +-100 (Table 1.1); "
                           + ("it looks like a PWM pulse width in us: map 1000..2000 us to "
                              "-100..100" if pwm else "rescale the channel"))
    top = max(float(np.abs(log[c].to_numpy()).max()) for c in STICKS)
    if 0.0 < top <= 1.0 + 1e-9:
        raise LogError(f"columns {', '.join(STICKS)} all stay within +-{top:.3g}: the sticks "
                       "look normalised to +-1; multiply them by 100 (the report's +-100 "
                       "units, Table 1.1)")


#: What a file holds, by its first bytes (`sniff`), as the error messages name it.
KINDS = {"empty": "nothing (0 bytes)", "gzip": "gzip-compressed data",
         "parquet": "a Parquet table", "blackbox": "a Betaflight blackbox log",
         "text": "plain text", "binary": "binary data of no known log format"}
#: The content each log suffix promises.
SUFFIX_KIND = {".csv": "text", ".csv.gz": "gzip", ".parquet": "parquet", ".pq": "parquet"}


def sniff(path: str | Path) -> str:
    """What `path` holds by its content, a key of `KINDS`: gzip magic ``1f 8b``, Parquet
    magic ``PAR1``, the blackbox header ``H Product:Blackbox``, text (in any 8-bit encoding),
    or binary."""
    with open(path, "rb") as fh:
        head = fh.read(4096)
    if not head:
        return "empty"
    if head[:2] == b"\x1f\x8b":
        return "gzip"
    if head[:4] == b"PAR1":
        return "parquet"
    if head.lstrip().startswith(b"H Product:Blackbox"):
        return "blackbox"
    # Text in any 8-bit encoding (a latin-1 comment, say) has no control bytes but tab, line
    # and page breaks and escape; binary data has them within its first few hundred bytes.
    # Which encoding the text is in is `_read_csv`'s question.
    return "binary" if _CONTROL_BYTES.search(head) else "text"


#: Bytes that plain text of any 8-bit encoding does not hold.
_CONTROL_BYTES = re.compile(rb"[\x00-\x08\x0e-\x1a\x1c-\x1f\x7f]")


def _suffix(path: Path) -> str:
    name = path.name.lower()
    return ".csv.gz" if name.endswith(".csv.gz") else path.suffix.lower()


def _mismatch(path: Path, suffix: str, kind: str) -> str:
    """The message for a file whose content `kind` is not what its `suffix` promises."""
    stem = path.name[:-len(suffix)]
    fix = {"gzip": f"rename it to {stem}.csv.gz",
           "text": f"rename it to {stem}.csv",
           "parquet": f"rename it to {stem}.parquet",
           "blackbox": f"rename it to {stem}.BBL so that it is decoded as a blackbox log",
           "empty": "export the log again",
           "binary": "check that this is the flight log you meant"}[kind]
    return (f"{path}: the name says {suffix} but the file holds {KINDS[kind]}"
            + (" (header 'H Product:Blackbox')" if kind == "blackbox" else "") + f"; {fix}")


def _utf8_text(path: Path, data: bytes) -> str:
    """The UTF-8 text of a CSV file's `data` whose comment lines (``#``) may be in another
    encoding: they are not data, so they are decoded as latin-1 and dropped by the reader.
    Binary data, and a data line that is not UTF-8, are refused naming the line."""
    if _CONTROL_BYTES.search(data):
        at = _CONTROL_BYTES.search(data).start()
        what = "decompresses to" if path.name.lower().endswith(".gz") else "holds"
        raise LogError(f"{path}: {what} binary data at byte {at:,}, not CSV text; check "
                       "that this is the flight log you meant")
    lines = data.split(b"\n")
    for number, line in enumerate(lines, 1):
        try:
            lines[number - 1] = line.decode("utf-8")
        except UnicodeDecodeError as exc:
            if not line.lstrip().startswith(b"#"):
                raise LogError(f"{path}, line {number}: text in an encoding other than UTF-8 "
                               f"(byte 0x{line[exc.start]:02x} at character {exc.start + 1}); "
                               "save the log as UTF-8") from None
            lines[number - 1] = line.decode("latin-1")
    return "\n".join(lines)


def _read_csv(path: Path) -> pd.DataFrame:
    """`pandas.read_csv` with its parser, codec and gzip errors as sentences about the file;
    a file that is not all UTF-8 is read through `_utf8_text`."""
    try:
        try:
            return pd.read_csv(path, comment="#")
        except UnicodeDecodeError:
            opener = gzip.open if path.name.lower().endswith(".gz") else open
            with opener(path, "rb") as fh:
                return pd.read_csv(io.StringIO(_utf8_text(path, fh.read())), comment="#")
    except pd.errors.EmptyDataError:
        raise LogError(f"{path}: no header row (the table is empty); a log starts with the "
                       f"header {','.join(LOG_COLUMNS)}") from None
    except pd.errors.ParserError as exc:
        text = str(exc)
        found = re.search(r"Expected (\d+) fields in line (\d+), saw (\d+)", text)
        if found:
            want, line, saw = found.groups()
            raise LogError(f"{path}, line {line}: {saw} fields where the header has {want}; "
                           "every row needs one value per header column (a stray comma or "
                           "two merged lines?)") from None
        found = re.search(r"EOF inside string starting at row (\d+)", text)
        if found:
            raise LogError(f"{path}, data row {found.group(1)}: a quoted field is never "
                           "closed; remove the stray quote character") from None
        raise LogError(f"{path}: not a readable CSV table ({text}); write it as "
                       "comma-separated text with one header row") from None
    except (EOFError, zlib.error, gzip.BadGzipFile) as exc:
        raise LogError(f"{path}: the gzip stream is truncated or damaged ({exc}); copy or "
                       "export the log again") from None


def _read_parquet(path: Path) -> pd.DataFrame:
    try:
        return pd.read_parquet(path)
    except ImportError:
        raise LogError(f"{path}: reading Parquet needs pyarrow, pandas' standard engine; "
                       "pip install pyarrow") from None
    except (ValueError, OSError) as exc:      # pyarrow's ArrowInvalid is a ValueError
        raise LogError(f"{path}: a damaged or truncated Parquet file "
                       f"({str(exc).splitlines()[0]}); write it again") from None


def load_log(path: str | Path, **kwargs) -> pd.DataFrame:
    """Read a CSV (optionally gzipped, ``.csv.gz``) or Parquet log and validate it
    (`validate_log`). The content must be what the name says (`sniff`): a gzip file named
    ``.csv``, a blackbox log named ``.csv`` and the like are refused with the rename that
    fixes them. Every message starts with the path."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"no log at {path}")
    if path.is_dir():
        raise LogError(f"{path} is a folder, not a log file; pass the log file itself")
    suffix = _suffix(path)
    if suffix in (".bbl", ".bfl"):
        raise LogError(f"{path}: a Betaflight blackbox log; decode it with "
                       "quadmodel.identification.blackbox.read_blackbox")
    if suffix not in SUFFIX_KIND:
        raise LogError(f"{path.name}: unknown log format {path.suffix!r}; use .csv, .csv.gz or "
                       ".parquet (Betaflight .bbl/.bfl: quadmodel.identification.blackbox.read_blackbox)")
    try:
        kind = sniff(path)
    except PermissionError:
        raise LogError(f"{path}: cannot be read (permission denied); make it readable") from None
    if kind != SUFFIX_KIND[suffix]:
        raise LogError(_mismatch(path, suffix, kind))
    table = _read_parquet(path) if kind == "parquet" else _read_csv(path)
    try:
        return validate_log(table, **kwargs)
    except LogError as exc:
        raise LogError(f"{path}: {exc}") from None


# --- 2. Vicon dropouts ---------------------------------------------------------------------

def find_dropouts(log: pd.DataFrame) -> np.ndarray:
    """Samples where Vicon lost the body and set the orientation to zero (Fig. 8.4): all
    three Euler angles exactly 0 while the vehicle was not level at both neighbours."""
    angles = log.loc[:, list(ANGLES)].to_numpy(dtype=float)
    zero = np.all(angles == 0.0, axis=1)
    level = np.all(np.abs(angles) < 1e-6, axis=1)
    mask = zero.copy()
    # A genuine level attitude lasts; a dropout sits between non-level samples. Runs of
    # zeros by their edges, so a log of zeros costs O(n), not O(n^2).
    edges = np.diff(np.concatenate([[0], zero.astype(np.int8), [0]]))
    for first, end in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        lo, hi = first - 1, end
        if (lo < 0 or level[lo]) and (hi >= len(zero) or level[hi]):
            mask[first:end] = False
    return mask


def repair_dropouts(log: pd.DataFrame, mask: np.ndarray | None = None) -> pd.DataFrame:
    """A copy of `log` with the orientation of dropout samples linearly interpolated from
    the neighbouring good samples (yaw interpolated unwrapped)."""
    mask = find_dropouts(log) if mask is None else np.asarray(mask, dtype=bool)
    out = log.copy()
    if not mask.any():
        return out
    t = out["t"].to_numpy()
    good = ~mask
    if good.sum() < 2:
        raise LogError("every sample is a dropout; nothing to interpolate from")
    for c in ANGLES:
        values = out[c].to_numpy(dtype=float)
        base = np.unwrap(values[good]) if c == "psi" else values[good]
        filled = np.interp(t, t[good], base)
        if c == "psi":
            filled = (filled + np.pi) % (2 * np.pi) - np.pi
        values = values.copy()
        values[mask] = filled[mask]
        out[c] = values
    return out


# --- 3. body rates -------------------------------------------------------------------------

def body_rates(log: pd.DataFrame, cutoff_hz: float = 25.0, zero_phase: bool = True
               ) -> pd.DataFrame:
    """Body rates ``w_phi, w_theta, w_psi`` [rad/s] from the logged Euler angles
    (Appendix A.1): yaw unwrapped, angles differentiated (central differences), filtered
    with the second-order 25-Hz Butterworth of ch. 10.2 and mapped with ``bH_e`` (eq. 3.7).

    ``zero_phase`` runs the filter forwards and backwards (``filtfilt``): identification
    works offline, and a causal filter's lag would be identified as plant dynamics.
    """
    t = log["t"].to_numpy(dtype=float)
    phi = log["phi"].to_numpy(dtype=float)
    theta = log["theta"].to_numpy(dtype=float)
    psi = np.unwrap(log["psi"].to_numpy(dtype=float))
    fs = 1.0 / np.median(np.diff(t))
    b, a = signal.butter(2, cutoff_hz, fs=fs)
    filt = (lambda v: signal.filtfilt(b, a, v)) if zero_phase else (lambda v: signal.lfilter(b, a, v))
    rates = [filt(np.gradient(v, t)) for v in (phi, theta, psi)]
    phi_d, theta_d, psi_d = rates
    # eq. 3.7: b_omega = bH_e(Theta) Theta_dot.
    w_phi = phi_d - np.sin(theta) * psi_d
    w_theta = np.cos(phi) * theta_d + np.sin(phi) * np.cos(theta) * psi_d
    w_psi = -np.sin(phi) * theta_d + np.cos(phi) * np.cos(theta) * psi_d
    return pd.DataFrame({"t": t, "w_phi": w_phi, "w_theta": w_theta, "w_psi": w_psi})


def body_rate_frame(log: pd.DataFrame, repair: bool = True) -> pd.DataFrame:
    """A validated log (dropouts repaired when `repair`) with the body rates ``w_phi,
    w_theta, w_psi`` [rad/s] of `body_rates` added: the tidy input of `sysid.fit_columns`."""
    log = validate_log(log)
    if not log.loc[:, list(ANGLES)].to_numpy().any():
        raise LogError("phi, theta and psi are 0 in every sample: the log holds no attitude "
                       "(Vicon never saw the body, or the angles were not exported); "
                       "export the log again with the angles")
    if repair:
        log = repair_dropouts(log)
    rates = body_rates(log)
    return log.assign(**{c: rates[c].to_numpy() for c in ("w_phi", "w_theta", "w_psi")})
