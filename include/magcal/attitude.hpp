// magcal: the attitude tools (Eigen only): heading, the gravity smoother, the
// magnetometer-to-IMU alignment, the joint refinement and the compass swing.
#pragma once

#include "magcal/attitude/alignment.hpp"
#include "magcal/attitude/alignment_result.hpp"
#include "magcal/attitude/gravity_track.hpp"
#include "magcal/attitude/heading.hpp"
#include "magcal/attitude/joint.hpp"
#include "magcal/attitude/mount.hpp"
#include "magcal/attitude/swing.hpp"
#include "magcal/attitude/tilt.hpp"
