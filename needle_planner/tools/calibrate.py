"""needle-calibrate: fit the curvature-force model k = a F^2 + b F + c to measured samples.

    needle-calibrate DATA.csv -o CALIBRATION.yaml [--plot FIT.png] [--source TEXT]
                     [--max-force N] [--example]

Input: a CSV file with a header line naming the columns `force_n` (tendon force, N, >= 0) and
`curvature_per_m` (curvature, 1/m); other columns are ignored. `#` lines before the header
describe where the data came from and become the calibration's `source` (after the file's path),
unless --source gives that text; blank lines and later `#` lines are skipped. At least 4 samples
and at least 3 distinct forces are needed (3 parameters, and one degree of freedom for their
uncertainties).

Fit: least squares (scipy.optimize.curve_fit) of k = a F^2 + b F + c. The parameters' standard
uncertainties are the square roots of the covariance diagonal, scaled by the residual variance
(the measurement noise is estimated from the residuals, not assumed). The fitted force range is
[min F, max F] of the data; the model is never used outside it. A fit is refused unless it is
increasing over that range (dk/dF = 2 a F + b > 0 at both ends, hence everywhere in between) and
gives a positive curvature at the top of the range.

Output: the calibration YAML that needle_planner.model.force_model.load_calibration reads (a, b, c,
force_range, max_force, source, example, and `fit` with the uncertainties and residual
statistics), under a comment block saying how it was produced. max_force is the top of the
fitted range unless --max-force sets a lower one inside it. The file is written only when the
fit is accepted, and replaced atomically.

Example data: the calibration gets `example: true`, and a header saying it is NOT a device
calibration, when a `#` line before the header contains the word "synthetic" (any case), or with
--example. Real measurements must not say "synthetic" in their comments; the planner warns while
it runs on an example calibration.

--plot FIT.png draws the samples, the fitted curve and the residuals (also when the fit is
refused, to show why).

Exit status: 0 calibration written; 1 data or fit error (the message on stderr names the file and
the line or column; nothing is written); 2 usage errors.

The bundled config/calibration_data_synthetic.csv is write_synthetic_csv()'s output.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import math
import os
import re
import shlex
import sys
import tempfile
import textwrap
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from needle_planner.model.force_model import CalibrationError, ForceModel, load_calibration

PROG = "needle-calibrate"
FORCE_COLUMN = "force_n"
CURVATURE_COLUMN = "curvature_per_m"
COLUMNS = (FORCE_COLUMN, CURVATURE_COLUMN)
MIN_SAMPLES = 4  # 3 parameters + 1 degree of freedom for the residual variance
MIN_DISTINCT_FORCES = 3  # a quadratic through fewer distinct forces is not determined
SYNTHETIC_MARK = re.compile(r"\bsynthetic\b", re.IGNORECASE)

# The generator of config/calibration_data_synthetic.csv (see write_synthetic_csv).
SYNTHETIC_A = 0.2  # 1/(m N^2)
SYNTHETIC_B = 3.0  # 1/(m N)
SYNTHETIC_C = 0.0  # 1/m
SYNTHETIC_SIGMA = 0.5  # 1/m, standard deviation of the Gaussian curvature noise
SYNTHETIC_SEED = 20240611  # numpy.random.default_rng seed
SYNTHETIC_FORCES = (0.0, 10.0, 41)  # N: numpy.linspace(0, 10, 41), 0.25 N apart


class DataError(ValueError):
    """Data that cannot be read or fitted; the message names the file and line or column."""


class FitRefused(DataError):
    """A fit the planner must not use (not increasing, or no positive curvature)."""


@dataclass(frozen=True)
class Samples:
    """Force/curvature samples read from a CSV file."""

    path: str  # as given
    forces: np.ndarray  # N
    curvatures: np.ndarray  # 1/m
    lines: tuple[int, ...]  # the file's line number of each sample (1-based)
    comments: tuple[str, ...]  # the `#` lines before the header, without the `#`

    @property
    def synthetic(self) -> bool:
        """True when a leading comment says the data is synthetic."""
        return any(SYNTHETIC_MARK.search(line) for line in self.comments)


@dataclass(frozen=True)
class Fit:
    """k = a F^2 + b F + c fitted on [force_min, force_max] N, with standard uncertainties."""

    a: float  # 1/(m N^2)
    b: float  # 1/(m N)
    c: float  # 1/m
    sigma_a: float
    sigma_b: float
    sigma_c: float
    force_min: float  # N
    force_max: float  # N
    residuals: np.ndarray  # 1/m, measured minus fitted, per sample
    r_squared: float

    @property
    def samples(self) -> int:
        return int(self.residuals.size)

    @property
    def residual_rms(self) -> float:
        """Root mean square of the residuals (1/m)."""
        return float(np.sqrt(np.mean(self.residuals**2)))

    @property
    def residual_max(self) -> float:
        """Largest |residual| (1/m)."""
        return float(np.max(np.abs(self.residuals)))

    def curvature(self, force):
        """Fitted curvature (1/m) at `force` (N, scalar or array)."""
        return (self.a * force + self.b) * force + self.c

    def slope(self, force: float) -> float:
        """dk/dF (1/(m N)) at `force` (N)."""
        return 2.0 * self.a * force + self.b


def _error(path: str, message: str, line: int | None = None) -> DataError:
    where = f"{path}:{line}" if line is not None else path
    return DataError(f"{where}: {message}")


def read_samples(path: str | Path) -> Samples:
    """Read a force/curvature CSV; raise DataError naming the file and line or column."""
    name = str(path)
    comments, header_line, forces, curvatures, lines = _parse_rows(name, _read_text(path))
    _check_samples(name, header_line, forces, curvatures, lines)
    return Samples(
        path=name,
        forces=np.array(forces),
        curvatures=np.array(curvatures),
        lines=tuple(lines),
        comments=tuple(comments),
    )


def _read_text(path: str | Path) -> str:
    name = str(path)
    try:
        return Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise _error(name, "no such file") from None
    except IsADirectoryError:
        raise _error(name, "is a directory, not a CSV file") from None
    except OSError as error:
        raise _error(name, f"cannot read: {error.strerror or error}") from None
    except UnicodeDecodeError as error:
        raise _error(name, f"not UTF-8 text ({error.reason} at byte {error.start})") from None


def _parse_rows(name: str, text: str):
    """(comments before the header, the header's line, forces, curvatures, their lines)."""
    comments: list[str] = []
    header: list[str] | None = None
    header_line = 0
    indices: tuple[int, int] = (0, 1)
    forces: list[float] = []
    curvatures: list[float] = []
    lines: list[int] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if header is None:
                comments.append(stripped[1:].strip())
            continue
        fields = [field.strip() for field in next(csv.reader([raw]))]
        if header is None:
            header, header_line = fields, number
            indices = _column_indices(name, number, header)
            continue
        if len(fields) != len(header):
            raise _error(
                name,
                f"{len(fields)} fields, but the header (line {header_line}) names "
                f"{len(header)}: {','.join(header)}",
                number,
            )
        force = _number(name, number, FORCE_COLUMN, fields[indices[0]])
        curvature = _number(name, number, CURVATURE_COLUMN, fields[indices[1]])
        if force < 0.0:
            raise _error(
                name, f"column {FORCE_COLUMN}: negative force {force:g} N (a tendon pulls)", number
            )
        forces.append(force)
        curvatures.append(curvature)
        lines.append(number)
    if header is None:
        raise _error(name, f"no header line; expected {','.join(COLUMNS)}")
    return comments, header_line, forces, curvatures, lines


def _check_samples(name: str, header_line: int, forces, curvatures, lines) -> None:
    """DataError unless there are enough samples over enough distinct forces to fit."""
    if len(forces) < MIN_SAMPLES:
        where = f"lines {lines[0]}-{lines[-1]}" if len(lines) > 1 else (
            f"line {lines[0]}" if lines else f"no data after the header (line {header_line})"
        )
        raise _error(
            name,
            f"{len(forces)} samples ({where}); the fit needs at least {MIN_SAMPLES} "
            "(3 parameters and their uncertainties)",
        )
    distinct = np.unique(forces)
    if distinct.size == 1:
        raise _error(
            name,
            f"column {FORCE_COLUMN}: every force is {forces[0]:g} N; the fit needs a range of "
            "forces",
        )
    if len(set(curvatures)) == 1:
        raise _error(
            name,
            f"column {CURVATURE_COLUMN}: every curvature is {curvatures[0]:g} 1/m; it does not "
            "change with force",
        )
    if distinct.size < MIN_DISTINCT_FORCES:
        raise _error(
            name,
            f"column {FORCE_COLUMN}: only {distinct.size} distinct forces "
            f"({', '.join(f'{f:g}' for f in distinct)} N); a quadratic needs at least "
            f"{MIN_DISTINCT_FORCES}",
        )


def _column_indices(path: str, line: int, header: list[str]) -> tuple[int, int]:
    names = [field.lower() for field in header]
    for column in names:
        if names.count(column) > 1:
            raise _error(path, f"column {column!r} appears twice in the header", line)
    missing = [column for column in COLUMNS if column not in names]
    if missing:
        raise _error(
            path,
            f"missing column {missing[0]!r} (the header names: {','.join(header)}; "
            f"expected {','.join(COLUMNS)})",
            line,
        )
    return names.index(FORCE_COLUMN), names.index(CURVATURE_COLUMN)


def _number(path: str, line: int, column: str, field: str) -> float:
    if not field:
        raise _error(path, f"column {column}: empty value", line)
    try:
        value = float(field)
    except ValueError:
        raise _error(path, f"column {column}: {field!r} is not a number", line) from None
    if not math.isfinite(value):
        raise _error(path, f"column {column}: {field!r} is not a finite number", line)
    return value


def _quadratic(force, a, b, c):
    return (a * force + b) * force + c


def _quadratic_jacobian(force, a, b, c):
    return np.column_stack([force * force, force, np.ones_like(force)])


def fit_quadratic(forces, curvatures, path: str = "data") -> Fit:
    """Least-squares fit of k = a F^2 + b F + c with standard uncertainties (no acceptance
    checks; see check_fit). Raises DataError when the covariance cannot be estimated."""
    from scipy.optimize import OptimizeWarning, curve_fit

    forces = np.asarray(forces, dtype=float)
    curvatures = np.asarray(curvatures, dtype=float)
    start = np.polyfit(forces, curvatures, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", OptimizeWarning)
        try:
            params, covariance = curve_fit(
                _quadratic, forces, curvatures, p0=start, jac=_quadratic_jacobian, method="lm"
            )
        except (OptimizeWarning, RuntimeError, ValueError) as error:
            raise DataError(f"{path}: the fit failed: {error}") from None
    sigmas = np.sqrt(np.diag(covariance))
    if not (np.all(np.isfinite(params)) and np.all(np.isfinite(sigmas))):
        raise DataError(f"{path}: the fit's covariance could not be estimated")
    a, b, c = (float(p) for p in params)
    residuals = curvatures - _quadratic(forces, a, b, c)
    total = float(np.sum((curvatures - curvatures.mean()) ** 2))
    r_squared = 1.0 - float(np.sum(residuals**2)) / total if total > 0.0 else float("nan")
    return Fit(
        a=a,
        b=b,
        c=c,
        sigma_a=float(sigmas[0]),
        sigma_b=float(sigmas[1]),
        sigma_c=float(sigmas[2]),
        force_min=float(forces.min()),
        force_max=float(forces.max()),
        residuals=residuals,
        r_squared=r_squared,
    )


def check_fit(fit: Fit, path: str = "data") -> None:
    """Raise FitRefused unless the fit increases over its range and ends at positive curvature."""
    for force in (fit.force_min, fit.force_max):
        slope = fit.slope(force)
        if not slope > 0.0:
            raise FitRefused(
                f"{path}: refused: the fit is not increasing over the fitted range "
                f"[{fit.force_min:g}, {fit.force_max:g}] N: dk/dF = 2aF + b = {slope:.4g} "
                f"1/(m N) at {force:g} N (a = {fit.a:.4g}, b = {fit.b:.4g}). The planner inverts "
                "k(F), so curvature must increase with force; check the data, or fit only the "
                "force range where it does"
            )
    top = fit.curvature(fit.force_max)
    if not top > 0.0:
        raise FitRefused(
            f"{path}: refused: the fit gives no positive curvature in the fitted range: "
            f"k({fit.force_max:g} N) = {top:.4g} 1/m"
        )


def source_text(samples: Samples, source: str | None = None) -> str:
    """The calibration's origin: the data file's path, then --source or the file's comments."""
    lines = [f"data: {samples.path}"]
    if source is not None:
        lines += [line.rstrip() for line in source.strip().splitlines()]
    else:
        lines += list(samples.comments)
    return "\n".join(lines)


class _Dumper(yaml.SafeDumper):
    pass


def _represent_str(dumper: yaml.SafeDumper, text: str):
    style = "|" if "\n" in text else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", text, style=style)


class _Flow(list):
    """A list written in flow style: [a, b]."""


class _FlowMap(dict):
    """A mapping written in flow style: {a: 1, b: 2}."""


_Dumper.add_representer(str, _represent_str)
_Dumper.add_representer(
    _Flow, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True)
)
_Dumper.add_representer(
    _FlowMap, lambda d, v: d.represent_mapping("tag:yaml.org,2002:map", v, flow_style=True)
)


def _dump(key: str, value, comment: str = "") -> str:
    text = yaml.dump(
        {key: value}, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=100,
        allow_unicode=True,
    )
    if comment and text.count("\n") == 1:
        text = f"{text.rstrip()}  # {comment}\n"
    return text


def calibration_yaml(
    fit: Fit,
    samples: Samples,
    *,
    max_force: float,
    source: str,
    example: bool,
    command: str,
    fitted_on: str,
    example_reason: str = "",
) -> str:
    """The calibration file's text: header comments, then the keys load_calibration reads."""
    header = [
        "# Curvature-force model of the ribbon: k = a F^2 + b F + c (k in 1/m, F in N).",
        f"# Produced by {PROG} (needle_planner/calibrate.py) on {fitted_on}:",
        f"#   {command}",
        f"# a least-squares fit to {fit.samples} samples of {samples.path}, valid only on the",
        f"# fitted force range [{fit.force_min:g}, {fit.force_max:g}] N (never extrapolated).",
        f"# Bending radius at max_force: {1e3 / fit.curvature(max_force):.1f} mm.",
        "# fit: standard uncertainties of a, b, c (sqrt of the covariance diagonal, scaled by the",
        "# residual variance); residuals (measured - fitted) in 1/m.",
    ]
    if example:
        header += [
            "# EXAMPLE VALUES, NOT A DEVICE CALIBRATION"
            + (f" ({example_reason})" if example_reason else "")
            + ". Replace this file",
            f"# with the output of {PROG} on force/curvature data measured on the device before",
            "# any use on hardware.",
        ]
    data_file = Path(samples.path).name
    body = (
        _dump("example", example)
        + _dump("source", source)
        + _dump("a", fit.a, "1/(m N^2)")
        + _dump("b", fit.b, "1/(m N)")
        + _dump("c", fit.c, "1/m")
        + _dump("force_range", _Flow([fit.force_min, fit.force_max]), "N, the fit covers these")
        + _dump("max_force", float(max_force), "N, never commanded above")
        + _dump(
            "fit",
            {
                "uncertainties": _FlowMap(a=fit.sigma_a, b=fit.sigma_b, c=fit.sigma_c),
                "residual_rms": fit.residual_rms,
                "residual_max": fit.residual_max,
                "r_squared": fit.r_squared,
                "samples": fit.samples,
                "fitted_on": fitted_on,
                "data_file": data_file,
            },
        )
    )
    return "\n".join(header) + "\n" + body


def plot_fit(samples: Samples, fit: Fit, path: str | Path, refused: str = "") -> None:
    """Write a PNG: samples and fitted curve above, residuals below (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (top, bottom) = plt.subplots(
        2, 1, figsize=(7.0, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]}
    )
    dense = np.linspace(fit.force_min, fit.force_max, 300)
    top.plot(samples.forces, samples.curvatures, "o", ms=4, color="tab:blue", label="samples")
    top.plot(dense, fit.curvature(dense), "-", color="tab:red", lw=2, label="fit")
    top.set_ylabel("curvature k (1/m)")
    top.grid(True, alpha=0.3)
    top.legend(loc="best", fontsize=8)
    title = (
        f"{Path(samples.path).name}: k = a F² + b F + c\n"
        f"a = {fit.a:.4g} ± {fit.sigma_a:.2g}, b = {fit.b:.4g} ± {fit.sigma_b:.2g}, "
        f"c = {fit.c:.4g} ± {fit.sigma_c:.2g}; R² = {fit.r_squared:.4f}, n = {fit.samples}"
    )
    top.set_title(title, fontsize=9)
    if refused:
        reason = textwrap.fill("REFUSED: " + refused.split(". ", 1)[0], width=95)
        figure.suptitle(reason, fontsize=8, color="darkred")
    bottom.axhline(0.0, color="black", lw=0.8)
    rms = fit.residual_rms
    bottom.axhspan(-rms, rms, color="tab:red", alpha=0.12, label=f"± RMS {rms:.3g} 1/m")
    bottom.plot(samples.forces, fit.residuals, "o", ms=4, color="tab:blue")
    bottom.set_xlabel("tendon force F (N)")
    bottom.set_ylabel("residual (1/m)")
    bottom.grid(True, alpha=0.3)
    bottom.legend(loc="best", fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def synthetic_samples(
    a: float = SYNTHETIC_A,
    b: float = SYNTHETIC_B,
    c: float = SYNTHETIC_C,
    sigma: float = SYNTHETIC_SIGMA,
    seed: int = SYNTHETIC_SEED,
    forces=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Forces (N) and noisy curvatures (1/m): k = a F^2 + b F + c + N(0, sigma^2)."""
    if forces is None:
        forces = np.linspace(*SYNTHETIC_FORCES)
    forces = np.asarray(forces, dtype=float)
    noise = np.random.default_rng(seed).normal(0.0, sigma, forces.size)
    return forces, _quadratic(forces, a, b, c) + noise


def write_synthetic_csv(path: str | Path) -> None:
    """Write config/calibration_data_synthetic.csv (the generator's defaults above)."""
    forces, curvatures = synthetic_samples()
    lo, hi, count = SYNTHETIC_FORCES
    lines = [
        "# synthetic: generated, NOT measured on a device; for examples and tests only.",
        f"# k = {SYNTHETIC_A} F^2 + {SYNTHETIC_B} F + {SYNTHETIC_C} (k in 1/m, F in N) plus "
        f"Gaussian noise, sigma {SYNTHETIC_SIGMA} 1/m;",
        f"# forces numpy.linspace({lo:g}, {hi:g}, {count}) N, noise "
        f"numpy.random.default_rng({SYNTHETIC_SEED}).normal(0, {SYNTHETIC_SIGMA}, {count});",
        "# curvatures rounded to 1e-4 1/m. Regenerate with needle_planner.tools.calibrate."
        "write_synthetic_csv.",
        ",".join(COLUMNS),
    ]
    lines += [f"{f:.2f},{k:.4f}" for f, k in zip(forces, curvatures, strict=True)]
    Path(path).write_text("\n".join(lines) + "\n")


def _max_force_arg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a positive force in N, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "Fit the ribbon's curvature-force model k = a F^2 + b F + c to force/curvature "
            "samples and write the calibration YAML the planner reads."
        ),
        epilog=(
            "Exit status: 0 written, 1 data or fit error (nothing written), 2 usage error. "
            "A '#' line before the CSV header containing 'synthetic' marks the result as "
            "example data (example: true)."
        ),
    )
    parser.add_argument(
        "data", metavar="DATA.csv",
        help=f"CSV with a header naming {FORCE_COLUMN} (N) and {CURVATURE_COLUMN} (1/m)",
    )
    parser.add_argument(
        "-o", "--output", metavar="CALIBRATION.yaml", required=True,
        help="calibration YAML to write",
    )
    parser.add_argument(
        "--plot", metavar="FIT.png", help="draw the samples, the fit and the residuals to a PNG"
    )
    parser.add_argument(
        "--source", metavar="TEXT",
        help="where the data came from (default: the CSV's leading '#' lines)",
    )
    parser.add_argument(
        "--max-force", type=_max_force_arg, metavar="N",
        help="largest force ever commanded, inside the fitted range (default: its top)",
    )
    parser.add_argument(
        "--example", action="store_true",
        help="mark the calibration as example values, not a device calibration",
    )
    return parser


def _write_atomically(path: Path, text: str) -> None:
    directory = path.parent if str(path.parent) else Path(".")
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(handle, "w") as stream:
            stream.write(text)
        # Check that the planner can read it before it replaces anything.
        load_calibration(temporary)
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def run(args: argparse.Namespace, command: str) -> int:
    samples = read_samples(args.data)
    fit = fit_quadratic(samples.forces, samples.curvatures, samples.path)
    try:
        check_fit(fit, samples.path)
    except FitRefused as error:
        if args.plot:
            plot_fit(samples, fit, args.plot, refused=str(error).split("refused: ", 1)[-1])
            print(f"{PROG}: plot of the refused fit written to {args.plot}", file=sys.stderr)
        raise
    max_force = fit.force_max if args.max_force is None else args.max_force
    if not fit.force_min < max_force <= fit.force_max:
        raise DataError(
            f"{samples.path}: --max-force {max_force:g} N is outside the fitted force range "
            f"({fit.force_min:g}, {fit.force_max:g}] N of column {FORCE_COLUMN}"
        )
    try:  # the same checks the planner makes when it loads the file
        ForceModel(fit.a, fit.b, fit.c, fit.force_min, fit.force_max, max_force)
    except CalibrationError as error:
        raise FitRefused(f"{samples.path}: refused: {error}") from None
    example = bool(args.example or samples.synthetic)
    reason = (
        "the data file says it is synthetic" if samples.synthetic
        else "marked --example" if args.example else ""
    )
    fitted_on = datetime.date.today().isoformat()
    text = calibration_yaml(
        fit, samples, max_force=max_force, source=source_text(samples, args.source),
        example=example, command=command, fitted_on=fitted_on, example_reason=reason,
    )
    if args.plot:
        plot_fit(samples, fit, args.plot)
    output = Path(args.output)
    try:
        _write_atomically(output, text)
    except OSError as error:
        raise DataError(f"{output}: cannot write: {error.strerror or error}") from None
    except CalibrationError as error:  # a bug here, never the data: say so plainly
        raise DataError(f"{output}: the written calibration does not load: {error}") from None
    print(
        f"k = a F^2 + b F + c on [{fit.force_min:g}, {fit.force_max:g}] N, {fit.samples} samples"
        f"\n  a = {fit.a:.6g} +/- {fit.sigma_a:.2g} 1/(m N^2)"
        f"\n  b = {fit.b:.6g} +/- {fit.sigma_b:.2g} 1/(m N)"
        f"\n  c = {fit.c:.6g} +/- {fit.sigma_c:.2g} 1/m"
        f"\n  residuals: RMS {fit.residual_rms:.4g} 1/m, max |r| {fit.residual_max:.4g} 1/m, "
        f"R^2 {fit.r_squared:.6f}"
        f"\n  max_force {max_force:g} N: k = {fit.curvature(max_force):.4g} 1/m "
        f"(radius {1e3 / fit.curvature(max_force):.1f} mm)"
        + (f"\n  example: true ({reason})" if example else "")
        + f"\ncalibration written to {output}"
        + (f"\nplot written to {args.plot}" if args.plot else "")
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.plot and not args.plot.lower().endswith(".png"):
        parser.error("--plot needs a .png file name")
    if Path(args.output).resolve() == Path(args.data).resolve():
        parser.error("the output would overwrite the data file")
    try:
        return run(args, shlex.join([PROG, *argv]))
    except DataError as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 1
    except OSError as error:  # e.g. the plot cannot be written
        print(f"{PROG}: {error.filename or ''}: {error.strerror or error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
