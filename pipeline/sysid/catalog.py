"""The public system-identification benchmarks rigtwin runs: their files, splits, units and published figures.

Contract
--------
:data:`BENCHMARKS` maps a benchmark name (``silverbox``, ``cascaded_tanks``, ``emps``) to a
:class:`Benchmark`: the official loader's function (``nonlinear_benchmarks.<loader>``, version
:data:`LOADER_VERSION`), the folder and archive name that loader's cache uses, every file it reads
with its **expected SHA-256** and size (:class:`DataFile`; a file is verified against this table
before any use, whichever way it arrived: the loader's own download turns TLS certificate checks
off), the output's physical unit and the factor from the loader's unit to it (RMSE is reported in
mV, V, mm as the benchmark defines), the citation and licence, and its official test sets.

:data:`TESTS` maps each ``BENCHMARK_TEST`` key of ``reports/benchmarks.json`` to
``(benchmark, index of the loader's test set)``. :data:`PUBLISHED` holds the published simulation
RMSE of the baselines and the state of the art on those test sets (Champneys, Beintema, Tóth,
Schoukens & Rogers 2024, "Baseline results for selected nonlinear system identification
benchmarks", arXiv:2405.10779, Table 2; state-of-the-art sources in docs/benchmarks.md).

The SHA-256 values are those of the files in the benchmarks' official archives as redistributed
by public repositories (docs/benchmarks.md lists the origin of each): the Cascaded Tanks values
equal the 4TU.ResearchData archive's (DOI 10.4121/12960104.v1).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LOADER_VERSION", "DataFile", "Benchmark", "BENCHMARKS", "TESTS", "PUBLISHED", "NEURAL_BASELINES"]

#: The version of ``nonlinear-benchmarks`` whose splits, sampling times and windows rigtwin uses.
LOADER_VERSION = "1.0.1"


@dataclass(frozen=True)
class DataFile:
    """One file the loader reads: its path in the loader's cache layout, and in a flat mirror."""

    loader_path: str        # relative to the cache folder, e.g. "Silverbox/SilverboxFiles/SNLS80mV.mat"
    mirror_path: str        # the same file in a flat mirror (<Benchmark>/<file>), e.g. "Silverbox/SNLS80mV.mat"
    sha256: str
    size: int


@dataclass(frozen=True)
class Benchmark:
    """One benchmark: where its files live, how the official loader splits it, what its output means."""

    name: str
    title: str
    loader: str                     # nonlinear_benchmarks.<loader>(...)
    cache_dir: str                  # the loader's folder under its cache, e.g. "Silverbox"
    archive: str                    # the archive the loader looks for before it downloads
    files: tuple[DataFile, ...]
    tests: tuple[str, ...]          # BENCHMARK_TEST keys, in the loader's order of test sets
    input_name: str
    output_name: str
    input_unit: str
    output_unit: str                # the unit the loader's y is in
    unit: str                       # the unit RMSE is reported in
    scale: float                    # report unit per loader unit (RMSE_report = scale * RMSE)
    url: str                        # where the official loader downloads it from
    citation: str
    licence: str


_SILVERBOX = Benchmark(
    name="silverbox", title="Silverbox (electronic Duffing oscillator)", loader="Silverbox",
    cache_dir="Silverbox", archive="SilverboxFiles.zip",
    files=(DataFile("Silverbox/SilverboxFiles/SNLS80mV.mat", "Silverbox/SNLS80mV.mat",
                    "5c7413a52255af0cb4e2f93fb6903beb92b08965ba1e6ad0a6ffedfed8477ed4", 2097520),
           DataFile("Silverbox/SilverboxFiles/Schroeder80mV.mat", "Silverbox/Schroeder80mV.mat",
                    "ec5a9740a4789aa20b9d84f387424c0218e843844807b30b367c218778339fb6", 2097520)),
    tests=("silverbox_multisine", "silverbox_arrow_full", "silverbox_arrow_no_extrapolation"),
    input_name="v1", output_name="v2", input_unit="V", output_unit="V", unit="mV", scale=1000.0,
    url="https://drive.google.com/file/d/17iS-6oBUUgrmiAcrZoG9S5sOaljZnDSy/view",
    citation="T. Wigren and J. Schoukens, Three free data sets for development and benchmarking in nonlinear "
             "system identification, European Control Conference (ECC) 2013, pp. 2933-2938",
    licence="no licence stated by the publisher (nonlinearbenchmark.org); cite the paper",
)

_CASCADED_TANKS = Benchmark(
    name="cascaded_tanks", title="Cascaded Tanks with overflow", loader="Cascaded_Tanks",
    cache_dir="Cascaded_Tanks", archive="CascadedTanksFiles.zip",
    files=(DataFile("Cascaded_Tanks/CascadedTanksFiles/dataBenchmark.mat", "CascadedTanks/dataBenchmark.mat",
                    "cb2f88d4388be4d3f2a24c6402fba804976aac5f2e1f26cda59ea0a38d016eab", 24401),),
    tests=("cascaded_tanks",),
    input_name="pump", output_name="level", input_unit="V", output_unit="V", unit="V", scale=1.0,
    url="https://data.4tu.nl/file/d4810b78-6cdd-48fe-8950-9bd601e5f47f/3b697e42-01a4-4979-a370-813a456c36f5",
    citation="M. Schoukens, P. Mattsson, T. Wigren and J.-P. Noel, Cascaded tanks benchmark combining soft and "
             "hard nonlinearities, Workshop on Nonlinear System Identification Benchmarks 2016; "
             "4TU.ResearchData, DOI 10.4121/12960104.v1",
    licence="CC BY-SA 4.0 (4TU.ResearchData)",
)

_EMPS = Benchmark(
    name="emps", title="Electro-Mechanical Positioning System", loader="EMPS",
    cache_dir="EMPS", archive="EMPS.zip",
    files=(DataFile("EMPS/DATA_EMPS.mat", "EMPS/DATA_EMPS.mat",
                    "6cf6814ae14618795da0101aae2bb97ff0c6351b0501b5492751b02b07facf7e", 626039),
           DataFile("EMPS/DATA_EMPS_PULSES.mat", "EMPS/DATA_EMPS_PULSES.mat",
                    "0eab75bb1f6b16228ee78791343a88bf9bfd9a51036ac9807d7b5fc11c0e1704", 630990)),
    tests=("emps",),
    input_name="vir", output_name="qm", input_unit="V", output_unit="m", unit="mm", scale=1000.0,
    url="https://drive.google.com/file/d/1zwoXYa9-3f8NQ0ohzmjpF7UxbNgRTHkS/view",
    citation="A. Janot, M. Gautier and M. Brunot, Data set and reference models of EMPS, Workshop on Nonlinear "
             "System Identification Benchmarks 2019, Eindhoven",
    licence="no licence stated by the publisher (nonlinearbenchmark.org); cite the paper",
)

BENCHMARKS: dict[str, Benchmark] = {b.name: b for b in (_SILVERBOX, _CASCADED_TANKS, _EMPS)}

TESTS: dict[str, tuple[str, int]] = {t: (b.name, i) for b in BENCHMARKS.values() for i, t in enumerate(b.tests)}

#: Champneys et al. 2024 (arXiv:2405.10779) Table 2, simulation RMSE on the official test sets, in
#: each benchmark's unit; "sota": the best published figure and its source (docs/benchmarks.md).
PUBLISHED: dict[str, dict[str, float | str]] = {
    "silverbox_multisine": {"lti_ss": 6.96, "lti_arx": 6.95, "pnarx": 0.640, "gp_narx": 0.301, "mlp_narx": 2.80,
                            "mlp_fir": 18.9, "rnn": 1.64, "gru": 1.49, "lstm": 1.50, "olstm": 1.51, "sota": 0.36,
                            "sota_source": "DT SUBNET (Beintema et al. 2023)"},
    "silverbox_arrow_full": {"lti_ss": 14.4, "lti_arx": 14.2, "pnarx": 2.25, "gp_narx": 0.60, "mlp_narx": 5.18,
                             "mlp_fir": 20.2, "rnn": 4.88, "gru": 2.80, "lstm": 2.68, "olstm": 2.38, "sota": 0.26,
                             "sota_source": "PNLSS (Paduart et al. 2010)"},
    "silverbox_arrow_no_extrapolation": {"lti_ss": 6.58, "lti_arx": 6.59, "pnarx": 0.571, "gp_narx": 0.259,
                                         "mlp_narx": 2.40, "mlp_fir": 15.3, "rnn": 1.73, "gru": 0.947,
                                         "lstm": 0.960, "olstm": 1.08, "sota": 0.32,
                                         "sota_source": "DT SUBNET (Beintema et al. 2023)"},
    "cascaded_tanks": {"lti_ss": 0.588, "lti_arx": 0.685, "pnarx": 0.413, "gp_narx": 0.622, "mlp_narx": 2.04,
                       "mlp_fir": 1.43, "rnn": 0.543, "gru": 0.396, "lstm": 0.490, "olstm": 0.471, "sota": 0.191,
                       "sota_source": "grey box (Worden et al. 2018)"},
    "emps": {"lti_ss": 5.53, "lti_arx": 12.6, "pnarx": 5.17, "gp_narx": 1690.0, "mlp_narx": 133.0, "mlp_fir": 121.0,
             "rnn": 89.2, "gru": 220.0, "lstm": 74.1, "olstm": 111.0, "sota": 2.64,
             "sota_source": "dynoNet (Forgione & Piga 2021)"},
}

#: The published neural baselines issue 18's first target is measured against.
NEURAL_BASELINES = ("mlp_narx", "mlp_fir", "rnn", "gru", "lstm", "olstm")
