# Google Benchmark suite (built by the top-level CMakeLists.txt when Google
# Benchmark is found). Run it with scripts/bench.sh (report in
# results/bench/bench_table.md; README, section Speed).
find_package(Threads REQUIRED)

add_library(revdmp_bench_common STATIC ${CMAKE_CURRENT_SOURCE_DIR}/bench_common.cpp)
target_include_directories(revdmp_bench_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(revdmp_bench_common PUBLIC revdmp_cli benchmark::benchmark)

# The suite: every stage, the rollouts, learning, the sweep throughput.
add_executable(revdmp_bench
  ${CMAKE_CURRENT_SOURCE_DIR}/bench_model.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/bench_learn.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/bench_rollout.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/bench_calibration.cpp)

# Re-planning a time-optimal speed profile (docs/profile.md), and the Ipopt
# transcription of the same problem.
add_executable(revdmp_bench_profile ${CMAKE_CURRENT_SOURCE_DIR}/bench_profile.cpp)
target_link_libraries(revdmp_bench_profile PRIVATE revdmp_bench_common benchmark::benchmark_main)
target_link_libraries(revdmp_bench PRIVATE revdmp_bench_common benchmark::benchmark_main Threads::Threads)

# Work-precision data (CSV): error against RHS evaluations and time for
# CVODE (BDF, Adams) at several tolerances and RK4 / Euler at several steps.
add_executable(revdmp_work_precision ${CMAKE_CURRENT_SOURCE_DIR}/work_precision.cpp)
target_link_libraries(revdmp_work_precision PRIVATE revdmp_bench_common)

# Peak RSS of a long streamed rollout (FixedStepIntegrator::Step, nothing
# stored) against its length, and of a stored Rollout() for contrast.
add_executable(revdmp_stream_memory ${CMAKE_CURRENT_SOURCE_DIR}/stream_memory.cpp)
target_link_libraries(revdmp_stream_memory PRIVATE revdmp_bench_common)

# Ceres fitting time (analysis/fit_report.md): ceres-trajectory on a 3-DOF,
# 1000-sample demonstration with N = 50. A program of its own: one fit takes
# seconds, which the suite's repetitions would multiply.
add_executable(revdmp_bench_fit ${CMAKE_CURRENT_SOURCE_DIR}/bench_fit.cpp)
target_link_libraries(revdmp_bench_fit PRIVATE revdmp_bench_common benchmark::benchmark_main)
