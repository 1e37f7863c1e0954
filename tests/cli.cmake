# Tests of the command-line tool (included by tests/CMakeLists.txt).
if(TARGET magcal_cli)
  find_package(nlohmann_json 3 REQUIRED CONFIG)
  magcal_add_test(test_cli SOURCES test_cli.cpp LIBS nlohmann_json::nlohmann_json)
  target_compile_definitions(test_cli PRIVATE MAGCAL_CLI_PATH="$<TARGET_FILE:magcal_cli>")
  add_dependencies(test_cli magcal_cli)
  if(TARGET magcal::geomag)
    target_compile_definitions(test_cli PRIVATE MAGCAL_CLI_HAS_GEOMAG)
  endif()
endif()

# The CSV reader against the one it replaced (tests/csv_reference.hpp): the same cells, values,
# line numbers and messages on tricky and random input.
if(TARGET magcal_cli_core)
  magcal_add_test(test_cli_csv SOURCES test_cli_csv.cpp LIBS magcal_cli_core OWN_INSTANCES SANITIZE_OPTIMISED)
endif()

# Real recordings from ../shared/data (present in CI, absent on a user's machine: the test then
# says so and is reported as skipped). Reads them with the CLI's CSV reader, and runs `magcal fit`
# on them when the CLI is built.
if(TARGET magcal_cli_core)
  magcal_add_test(test_broad SOURCES test_broad.cpp LIBS magcal_cli_core SANITIZE_OPTIMISED)
  target_compile_definitions(test_broad PRIVATE MAGCAL_SHARED_DATA_DIR="${PROJECT_SOURCE_DIR}/../shared/data")
  # The message each case prints without the recordings, which CTest matches to report skipped.
  set_tests_properties(test_broad PROPERTIES SKIP_REGULAR_EXPRESSION "real-data test skipped")
  # The CLI on the recordings checks figures, which a sanitizer does not change; under it each
  # run takes minutes (test_cli runs the same code sanitized on short logs).
  if(TARGET magcal_cli AND NOT MAGCAL_SANITIZED_BUILD)
    find_package(nlohmann_json 3 REQUIRED CONFIG)
    target_link_libraries(test_broad PRIVATE nlohmann_json::nlohmann_json)
    target_compile_definitions(test_broad PRIVATE MAGCAL_CLI_PATH="$<TARGET_FILE:magcal_cli>")
    add_dependencies(test_broad magcal_cli)
  endif()
endif()

# magcal export: the conversion (apps/export.cpp, through magcal_cli_core) and the command.
if(TARGET magcal_cli)
  magcal_add_test(test_export SOURCES test_export.cpp LIBS magcal_cli_core nlohmann_json::nlohmann_json)
  target_compile_definitions(test_export PRIVATE MAGCAL_CLI_PATH="$<TARGET_FILE:magcal_cli>")
  add_dependencies(test_export magcal_cli)
endif()
