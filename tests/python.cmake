# The Python package's tests (python/tests, pytest) through CTest, when the module can be built:
# Python 3.9+ with its headers, nanobind and pytest. They come from the venv that
# scripts/install-deps.sh makes (build/python-venv or $MAGCAL_PYTHON_VENV, pinned) or, failing that, from the
# Python on PATH. When something is missing, one test says what and is reported as skipped.
# Nothing is downloaded here.
if(NOT MAGCAL_BUILD_PYTHON)
  return()
endif()

if(DEFINED ENV{MAGCAL_PYTHON_VENV})
  set(_pymagcal_venv_python "$ENV{MAGCAL_PYTHON_VENV}/bin/python")
else()
  set(_pymagcal_venv_python "${PROJECT_SOURCE_DIR}/build/python-venv/bin/python")
endif()
if(NOT DEFINED Python_EXECUTABLE AND EXISTS "${_pymagcal_venv_python}")
  set(Python_EXECUTABLE "${_pymagcal_venv_python}")
endif()
find_package(Python 3.9 COMPONENTS Interpreter Development.Module)

set(_pymagcal_missing "")
if(NOT Python_FOUND)
  set(_pymagcal_missing "Python 3.9+ with its development headers (python3-dev)")
else()
  execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                  OUTPUT_VARIABLE _pymagcal_nb_dir OUTPUT_STRIP_TRAILING_WHITESPACE
                  RESULT_VARIABLE _pymagcal_nb_rc ERROR_QUIET)
  execute_process(COMMAND "${Python_EXECUTABLE}" -c "import numpy, pytest"
                  RESULT_VARIABLE _pymagcal_np_rc OUTPUT_QUIET ERROR_QUIET)
  if(NOT _pymagcal_nb_rc EQUAL 0)
    set(_pymagcal_missing "nanobind for ${Python_EXECUTABLE}")
  elseif(NOT _pymagcal_np_rc EQUAL 0)
    set(_pymagcal_missing "numpy and pytest for ${Python_EXECUTABLE}")
  endif()
endif()

if(NOT _pymagcal_missing STREQUAL "")
  set(_pymagcal_reason "python tests skipped: no ${_pymagcal_missing}; run ./scripts/install-deps.sh --python")
  message(STATUS "magcal: ${_pymagcal_reason}")
  # The message, which CTest matches to report the test as skipped (not passed).
  add_test(NAME python_tests COMMAND ${CMAKE_COMMAND} -E echo "${_pymagcal_reason}")
  set_tests_properties(python_tests PROPERTIES SKIP_REGULAR_EXPRESSION "python tests skipped")
  return()
endif()

find_package(nanobind CONFIG REQUIRED PATHS "${_pymagcal_nb_dir}" NO_DEFAULT_PATH)
include("${PROJECT_SOURCE_DIR}/python/module.cmake")
set(_pymagcal_pkg "${CMAKE_CURRENT_BINARY_DIR}/python/pymagcal")
pymagcal_add_module(pymagcal_core "${_pymagcal_pkg}")
# The explicit instantiations the tests share (instances/), and their float extras, linked into
# the module instead of compiled again in its four fit_*.cpp (position-independent for that).
set_target_properties(magcal_instances_float magcal_instances_double magcal_instances_float_extras
                      PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_link_libraries(pymagcal_core PRIVATE magcal_instances magcal_instances_float_extras)
target_compile_definitions(pymagcal_core PRIVATE MAGCAL_PYMAGCAL_SHARED_INSTANCES)
# The pure-Python part next to the extension, so the build tree holds an importable package.
file(GLOB _pymagcal_py CONFIGURE_DEPENDS "${PROJECT_SOURCE_DIR}/python/pymagcal/*.py"
                                         "${PROJECT_SOURCE_DIR}/python/pymagcal/*.pyi"
                                         "${PROJECT_SOURCE_DIR}/python/pymagcal/py.typed")
add_custom_target(pymagcal_python_files ALL
  COMMAND ${CMAKE_COMMAND} -E make_directory "${_pymagcal_pkg}"
  COMMAND ${CMAKE_COMMAND} -E copy_if_different ${_pymagcal_py} "${_pymagcal_pkg}" VERBATIM)
add_dependencies(pymagcal_core pymagcal_python_files)

set(_pymagcal_env "PYTHONPATH=${CMAKE_CURRENT_BINARY_DIR}/python" "PYTHONDONTWRITEBYTECODE=1")
if(TARGET magcal_cli)
  list(APPEND _pymagcal_env "MAGCAL_CLI=$<TARGET_FILE:magcal_cli>")
endif()
add_test(NAME python_tests
         COMMAND "${Python_EXECUTABLE}" -m pytest -q -rs -p no:cacheprovider
                 "${PROJECT_SOURCE_DIR}/python/tests"
         WORKING_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}")
set_tests_properties(python_tests PROPERTIES ENVIRONMENT "${_pymagcal_env}" TIMEOUT 600)
