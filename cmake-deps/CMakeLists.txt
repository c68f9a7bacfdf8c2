# Finds MPI, PETSc and parallel HDF5 and writes the flags meltpoint's build script reads.
#
#   cmake -S cmake-deps -B build/deps            # Debian: no variables needed
#   PETSC_DIR=... PETSC_ARCH=... HDF5_DIR=... cmake -S cmake-deps -B build/deps   # cluster
#
# Output: <build>/meltpoint-deps.txt with KEY=VALUE lines (values ';'-separated lists).
cmake_minimum_required(VERSION 3.18)
project(meltpoint_deps LANGUAGES C)

find_package(MPI REQUIRED COMPONENTS C)
find_package(PkgConfig REQUIRED)

# PETSc: PETSC_DIR/PETSC_ARCH (cluster, Spack, modules) take precedence over the system one.
if(DEFINED ENV{PETSC_DIR})
  set(_petsc_pc "$ENV{PETSC_DIR}/$ENV{PETSC_ARCH}/lib/pkgconfig")
  if(NOT EXISTS "${_petsc_pc}")
    set(_petsc_pc "$ENV{PETSC_DIR}/lib/pkgconfig")
  endif()
  set(ENV{PKG_CONFIG_PATH} "${_petsc_pc}:$ENV{PKG_CONFIG_PATH}")
  message(STATUS "meltpoint: PETSc from PETSC_DIR=$ENV{PETSC_DIR} PETSC_ARCH=$ENV{PETSC_ARCH}")
endif()
pkg_search_module(PETSC REQUIRED IMPORTED_TARGET PETSc petsc)

# Parallel HDF5: HDF5_DIR (or a loaded module) first, then Debian's OpenMPI flavour.
set(HDF5_PREFER_PARALLEL TRUE)
if(NOT DEFINED ENV{HDF5_DIR} AND EXISTS "/usr/lib/x86_64-linux-gnu/hdf5/openmpi")
  set(HDF5_ROOT "/usr/lib/x86_64-linux-gnu/hdf5/openmpi")
  set(HDF5_C_INCLUDE_DIRS_HINT "/usr/include/hdf5/openmpi")
endif()
find_package(HDF5 REQUIRED COMPONENTS C)
if(NOT HDF5_IS_PARALLEL)
  message(FATAL_ERROR "meltpoint needs a parallel (MPI) HDF5; found a serial one at ${HDF5_INCLUDE_DIRS}. "
                      "Set HDF5_DIR to a parallel build or install libhdf5-openmpi-dev.")
endif()

set(_out "${CMAKE_BINARY_DIR}/meltpoint-deps.txt")
file(WRITE  "${_out}" "ROUTE=cmake\n")
file(APPEND "${_out}" "PETSC_VERSION=${PETSC_VERSION}\n")
file(APPEND "${_out}" "PETSC_INCLUDE_DIRS=${PETSC_INCLUDE_DIRS}\n")
file(APPEND "${_out}" "PETSC_LIBRARY_DIRS=${PETSC_LIBRARY_DIRS}\n")
file(APPEND "${_out}" "PETSC_LIBRARIES=${PETSC_LIBRARIES}\n")
file(APPEND "${_out}" "MPI_VERSION=${MPI_C_VERSION}\n")
file(APPEND "${_out}" "MPI_INCLUDE_DIRS=${MPI_C_INCLUDE_DIRS}\n")
file(APPEND "${_out}" "MPI_LIBRARIES=${MPI_C_LIBRARIES}\n")
file(APPEND "${_out}" "HDF5_VERSION=${HDF5_VERSION}\n")
file(APPEND "${_out}" "HDF5_INCLUDE_DIRS=${HDF5_INCLUDE_DIRS}\n")
file(APPEND "${_out}" "HDF5_LIBRARIES=${HDF5_C_LIBRARIES}\n")
message(STATUS "meltpoint: PETSc ${PETSC_VERSION}, MPI ${MPI_C_VERSION}, HDF5 ${HDF5_VERSION} (parallel) -> ${_out}")
