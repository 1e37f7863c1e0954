# magcal::geomag tests. Included by tests/CMakeLists.txt (owned by the lead) as
#   include(geomag.cmake)
# It registers only what exists: the model byte-equality check needs the converter
# (MAGCAL_BUILD_TOOLS), the C++ test needs magcal::geomag (GeographicLib found).

# Regenerate data/magnetic/*.wmm* from data/magnetic/sources and require identical bytes.
if(TARGET magcal_model_convert)
  add_test(NAME geomag_models_up_to_date
           COMMAND "${CMAKE_COMMAND}" "-DCONVERTER=$<TARGET_FILE:magcal_model_convert>"
                   "-DSOURCE_DIR=${MAGCAL_MAGNETIC_SOURCE_DIR}"
                   "-DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/geomag_models"
                   -P "${MAGCAL_GEOMAG_DIR}/MagcalCheckModels.cmake")
endif()

if(TARGET magcal::geomag)
  # Paths for the test, as source-file properties so they apply whatever target builds it.
  set_property(SOURCE "${CMAKE_CURRENT_LIST_DIR}/test_geomag.cpp" APPEND PROPERTY
    COMPILE_DEFINITIONS "MAGCAL_TEST_DATA_DIR=\"${CMAKE_CURRENT_LIST_DIR}/data\""
                        "MAGCAL_TEST_MAGNETIC_DIR=\"${MAGCAL_MAGNETIC_SOURCE_DIR}\"")
  # Not through magcal_add_test() (its signature has changed while this was written): the same
  # result, using the lead's Catch2 main library when it exists.
  add_executable(test_geomag "${CMAKE_CURRENT_LIST_DIR}/test_geomag.cpp")
  if(TARGET magcal_test_main)
    target_link_libraries(test_geomag PRIVATE magcal_test_main)
  else()
    # Included without tests/CMakeLists.txt: Catch2 v3 or v2 directly, "catch.hpp" shim in tests/.
    find_package(Catch2 REQUIRED)
    if(Catch2_VERSION VERSION_GREATER_EQUAL 3)
      target_link_libraries(test_geomag PRIVATE Catch2::Catch2WithMain)
      target_compile_definitions(test_geomag PRIVATE MAGCAL_CATCH2_V3)
    else()
      target_compile_definitions(test_geomag PRIVATE CATCH_CONFIG_MAIN)
      target_link_libraries(test_geomag PRIVATE Catch2::Catch2)
    endif()
    target_include_directories(test_geomag PRIVATE "${CMAKE_CURRENT_LIST_DIR}")
  endif()
  target_link_libraries(test_geomag PRIVATE magcal::geomag magcal_warnings)
  add_test(NAME test_geomag COMMAND test_geomag)
endif()

# `magcal field` (apps/cmd_field.cpp): through the CLI itself when the build has it (with
# magcal::geomag it carries the subcommand), else through a one-subcommand driver (needs CLI11
# and nlohmann_json, as the CLI does), so the subcommand is tested before (or without) the full
# CLI; the driver compiled cmd_field.cpp a second time in every build (45 s of job time under the
# sanitizers). 2025-01-01 is WMM2025's epoch, so NOAA's first test row (80 N 0 E, 0 km:
# X 6521.6, Y 145.9, Z 54791.5, F 55178.5, I 83.21, D 1.28) applies.
find_package(CLI11 CONFIG QUIET)
find_package(nlohmann_json CONFIG QUIET)
set(_magcal_field_cmd "")
if(TARGET magcal::geomag AND TARGET magcal_cli)
  set(_magcal_field_cmd $<TARGET_FILE:magcal_cli>)
elseif(TARGET magcal::geomag AND TARGET CLI11::CLI11 AND TARGET nlohmann_json::nlohmann_json)
  set(_magcal_apps_dir "${CMAKE_CURRENT_LIST_DIR}/../apps")
  add_executable(geomag_field_driver "${CMAKE_CURRENT_LIST_DIR}/geomag_field_driver.cpp"
                                     "${_magcal_apps_dir}/cmd_field.cpp")
  target_include_directories(geomag_field_driver PRIVATE "${_magcal_apps_dir}")
  target_link_libraries(geomag_field_driver PRIVATE magcal::geomag CLI11::CLI11
                                                    nlohmann_json::nlohmann_json magcal_warnings)
  set(_magcal_field_cmd geomag_field_driver)
  unset(_magcal_apps_dir)
endif()
if(_magcal_field_cmd)
  add_test(NAME geomag_cli_field_wmm2025
           COMMAND ${_magcal_field_cmd} field --location 80,0,0 --date 2025-01-01
                   --field-model wmm2025 --magnetic-path "${MAGCAL_MAGNETIC_SOURCE_DIR}")
  set_tests_properties(geomag_cli_field_wmm2025 PROPERTIES PASS_REGULAR_EXPRESSION
    "\"declination\": 1\\.28[0-4].*\"down\": 54791\\.[45].*\"east\": 145\\.(8[5-9]|9[0-4]).*\"horizontal\": 6523\\.2.*\"inclination\": 83\\.21[0-4].*\"north\": 6521\\.[56].*\"total\": 55178\\.[45]")
  add_test(NAME geomag_cli_field_out_of_range
           COMMAND ${_magcal_field_cmd} field --location 45,10,0 --date 2031-01-01
                   --magnetic-path "${MAGCAL_MAGNETIC_SOURCE_DIR}")
  set_tests_properties(geomag_cli_field_out_of_range PROPERTIES
    PASS_REGULAR_EXPRESSION "magcal field: date 2031 is outside igrf14's validity 1900 to 2030")
  add_test(NAME geomag_cli_field_bad_latitude
           COMMAND ${_magcal_field_cmd} field --location 91,10,0 --date 2026-01-01
                   --magnetic-path "${MAGCAL_MAGNETIC_SOURCE_DIR}")
  set_tests_properties(geomag_cli_field_bad_latitude PROPERTIES
    PASS_REGULAR_EXPRESSION "magcal field: latitude 91 deg is outside \\[-90, 90\\]")
endif()
unset(_magcal_field_cmd)
