/*
 * pernnbot: sensors.h -- SCR-compatible sensors computed from the TORCS car and track state.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 *
 * Conventions (those of the SCR championship server, checked against real SCR logs):
 *   trackPos   toMiddle / (segment width / 2); + = left; +-1 = main-track edge
 *   angle      track-axis direction minus car heading, normalised to [-pi, pi];
 *              + = the car points to the right of the axis
 *   track[i]   distance from the car's centre of gravity along a ray at finder angle a_i
 *              (degrees, + = clockwise/right) to the main-track edge, clipped at range;
 *              all -1 while the car is off the main track (|trackPos| > 1)
 *   opponents  36 sectors of 10 deg clockwise from -180 (behind); distance between centres of
 *              gravity of the nearest car in each sector, range when none
 *   speedX/Y/Z km/h in the car frame; rpm = engine speed x 10 (as SCR); z above the surface
 */
#ifndef PERNNBOT_SENSORS_H
#define PERNNBOT_SENSORS_H

#include <car.h>
#include <raceman.h>
#include <track.h>

#include "protocol.h"

class ScrSensors {
  public:
    /* angles in degrees (+ = clockwise), range in metres */
    void init(const double *track_angles_deg, double range);
    /* Called once per tick before any other sensor: integrates distRaced like SCR does. */
    void update(tCarElt *car, tSituation *s, tTrack *track, double *values);
    /* Distance to the main-track edge along a ray at rel_deg from the car axis (+ = right). */
    double rangeFinder(const tCarElt *car, double rel_deg) const;
    double finder_s = 0.0; /* wall time spent in the 19 track finders (profile) */

  private:
    void opponents(const tCarElt *car, const tSituation *s, double *out) const;

    double angles_rad_[PNB_N_TRACK];
    double range_ = 200.0;
    double dist_raced_ = 0.0;
    double prev_from_start_ = -1.0;
};

/* |value| is finite for every entry of values[0 .. n) */
bool allFinite(const double *values, int n);

/* The state TORCS integrates is usable (positions and speeds are finite). */
bool carStateFinite(const tCarElt *car);

#endif
