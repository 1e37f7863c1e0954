# The magcal command-line tool (CLI11 and nlohmann-json from Debian; the core stays Eigen-only).
find_package(CLI11 CONFIG QUIET)
if(NOT CLI11_FOUND)
  find_path(MAGCAL_CLI11_INCLUDE CLI/CLI.hpp REQUIRED)
  add_library(CLI11::CLI11 INTERFACE IMPORTED)
  target_include_directories(CLI11::CLI11 INTERFACE ${MAGCAL_CLI11_INCLUDE})
endif()
find_package(nlohmann_json 3 REQUIRED CONFIG)

# export.cpp: the conversion of a calibration to autopilot parameters (magcal export), here so
# that tests/test_export.cpp calls it directly.
# log_*.cpp: the native ULog and DataFlash readers and the choice of reader by a file's first
# bytes (magcal fit flight.ulg|flight.bin).
add_library(magcal_cli_core STATIC csv.cpp calibration_file.cpp plot_svg.cpp export.cpp log_ulog.cpp
                                   log_dataflash.cpp log_format.cpp log_input.cpp)
target_include_directories(magcal_cli_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(magcal_cli_core PUBLIC magcal::magcal PRIVATE nlohmann_json::nlohmann_json magcal_warnings)

# magcal fit is four translation units: the command (cmd_fit.cpp), the JSON of its results
# (fit_json.cpp), its alignment step (fit_alignment.cpp) and the vector fit with the logged
# attitude (fit_vector.cpp); they compile in parallel.
add_executable(magcal_cli main.cpp cmd_fit.cpp fit_json.cpp fit_alignment.cpp fit_vector.cpp cmd_apply.cpp
                          cmd_heading.cpp cmd_export.cpp)
set_target_properties(magcal_cli PROPERTIES OUTPUT_NAME magcal)
# magcal_instances_double: TwoStep, diagnose and auto_fit in double, compiled in their own
# translation units (instances/) in parallel with the fit's instead of inside them.
target_link_libraries(magcal_cli PRIVATE magcal_cli_core magcal::magcal magcal_instances_double
                                         CLI11::CLI11 nlohmann_json::nlohmann_json magcal_warnings)
if(TARGET magcal::geomag)
  target_sources(magcal_cli PRIVATE cmd_field.cpp)
  target_link_libraries(magcal_cli PRIVATE magcal::geomag)
  target_compile_definitions(magcal_cli PRIVATE MAGCAL_HAVE_GEOMAG)
endif()

# Sanitized builds (the sanitize preset): the commands' own translation units at -O0, which ASan
# and UBSan instrument no less; the work they call (the instances, the CSV and calibration-file
# readers of magcal_cli_core) keeps the preset's -O1.
# fit_alignment.cpp and fit_vector.cpp keep -O1: the alignment, the joint refinement and the
# vector fit they instantiate are the work of the CLI test's longest cases (at -O0 the joint
# case took 108 of test_cli's 122 s, the vector case 37 s; CI's time).
if(MAGCAL_SANITIZED_BUILD)
  target_compile_options(magcal_cli PRIVATE -O0)
  set_source_files_properties(fit_alignment.cpp fit_vector.cpp PROPERTIES COMPILE_OPTIONS -O1)
endif()

if(MAGCAL_INSTALL)
  install(TARGETS magcal_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
