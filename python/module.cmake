# pymagcal_add_module(<target> <package_dir>): the nanobind extension pymagcal._core, built from
# python/src against magcal::magcal (and magcal::geomag when that target exists), with the
# exporter of the CLI (apps/export.cpp: magcal export's conversion, calibration_file.cpp: its
# reading of a calibration) and its log and
# CSV readers and input (apps/log_ulog.cpp, log_dataflash.cpp, log_format.cpp, csv.cpp,
# log_input.cpp: std, Eigen and nlohmann_json). Used by python/CMakeLists.txt (the wheel,
# through scikit-build-core) and tests/python.cmake (the module in the build tree that the
# pytest suite imports). Needs find_package(Python ... Development.Module) and
# find_package(nanobind CONFIG) done by the caller.
set(PYMAGCAL_SOURCE_DIR "${CMAKE_CURRENT_LIST_DIR}")

function(pymagcal_add_module target package_dir)
  # NOMINSIZE: nanobind would add -Os, which costs the Eigen QR of the fit several times its -O3 speed.
  nanobind_add_module(${target} NB_STATIC NOMINSIZE
    "${PYMAGCAL_SOURCE_DIR}/src/module.cpp"
    "${PYMAGCAL_SOURCE_DIR}/src/fit_d3.cpp"
    "${PYMAGCAL_SOURCE_DIR}/src/fit_d2.cpp"
    "${PYMAGCAL_SOURCE_DIR}/src/fit_f3.cpp"
    "${PYMAGCAL_SOURCE_DIR}/src/fit_f2.cpp"
    "${PYMAGCAL_SOURCE_DIR}/src/export.cpp"
    "${PYMAGCAL_SOURCE_DIR}/../apps/export.cpp"
    "${PYMAGCAL_SOURCE_DIR}/src/logs.cpp"
    "${PYMAGCAL_SOURCE_DIR}/../apps/calibration_file.cpp"
    "${PYMAGCAL_SOURCE_DIR}/../apps/csv.cpp"
    "${PYMAGCAL_SOURCE_DIR}/../apps/log_input.cpp"
    "${PYMAGCAL_SOURCE_DIR}/../apps/log_format.cpp"
    "${PYMAGCAL_SOURCE_DIR}/../apps/log_ulog.cpp"
    "${PYMAGCAL_SOURCE_DIR}/../apps/log_dataflash.cpp")
  # export.hpp, log_reader.hpp, csv.hpp, log_input.hpp; the rest of apps/ (CLI11) stays out of the module.
  target_include_directories(${target} PRIVATE "${PYMAGCAL_SOURCE_DIR}/../apps")
  set_target_properties(${target} PROPERTIES OUTPUT_NAME _core
                                             LIBRARY_OUTPUT_DIRECTORY "${package_dir}")
  target_link_libraries(${target} PRIVATE magcal::magcal)
  # log_input.cpp describes a log in JSON (Debian's nlohmann-json3-dev, header-only).
  find_package(nlohmann_json 3 REQUIRED)
  target_link_libraries(${target} PRIVATE nlohmann_json::nlohmann_json)
  if(TARGET magcal::geomag)
    target_link_libraries(${target} PRIVATE magcal::geomag)
    target_compile_definitions(${target} PRIVATE MAGCAL_HAVE_GEOMAG)
  endif()
endfunction()
