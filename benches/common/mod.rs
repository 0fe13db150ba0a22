//! What a benchmark ran on, printed before its times. This project's 2-core virtual machine is
//! not always the same processor: on one day an EPYC with AVX-512, on another a Zen-1-class
//! EPYC whose 128-bit floating-point units split every AVX2 operation in two, and the same
//! binary's wall times differ by a factor of two to three between them. Times without the
//! processor they were taken on cannot be compared.

/// One line: the processor (`/proc/cpuinfo`'s model name, family and model), its logical CPUs,
/// which of AVX2, FMA and AVX-512F it reports, and the vectors the step loops use
/// ([`drillsim::solvers::vector_path`]).
pub fn host_line() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |key: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == key))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let flags = field("flags").unwrap_or_default();
    let has: Vec<&str> = ["avx2", "fma", "avx512f"]
        .into_iter()
        .filter(|f| flags.split_whitespace().any(|g| g == *f))
        .collect();
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!(
        "host: {} (family {}, model {}), {cpus} logical CPUs, reports {}; step loops use {}",
        field("model name").unwrap_or_else(|| "unknown processor".into()),
        field("cpu family").unwrap_or_else(|| "?".into()),
        field("model").unwrap_or_else(|| "?".into()),
        if has.is_empty() {
            "none of AVX2, FMA, AVX-512F".to_string()
        } else {
            has.join(", ")
        },
        drillsim::solvers::vector_path(),
    )
}
