# Estimation tests (issue 4): the EKF baseline and the Cramer-Rao bound.
# Included by tests/CMakeLists.txt. The benchmark smoke run is registered at the end.
# test_ekf builds the filter under Eigen's allocation guard: its own copies, not the shared ones.
# Both are fixed-size numerics with no buffer or index of their own to check, and the heaviest
# test translation units under the sanitizers (220 and 80 s there): the sanitize preset leaves
# them to the Release and cross builds, and the cross presets leave the Cramer-Rao bound (plain
# double algebra of a deterministic matrix, no float path to round differently) to x86-64.
option(MAGCAL_TEST_EKF "Build tests/test_ekf.cpp" ON)
option(MAGCAL_TEST_CRLB "Build tests/test_crlb.cpp" ON)
if(MAGCAL_TEST_EKF)
  magcal_add_test(test_ekf SOURCES test_ekf.cpp OWN_INSTANCES)
endif()
if(MAGCAL_TEST_CRLB)
  magcal_add_test(test_crlb SOURCES test_crlb.cpp)
endif()

# The benchmark's smoke run: completes, and every figure that must be finite is (not a speed test).
if(TARGET magcal_bench)
  add_test(NAME magcal_bench_smoke
           COMMAND magcal_bench --smoke --out ${CMAKE_CURRENT_BINARY_DIR}/bench-smoke-results)
  set_tests_properties(magcal_bench_smoke PROPERTIES TIMEOUT 120 LABELS bench)
endif()
