/*
 * pernnbot: sensors.cpp -- SCR-compatible sensors (see sensors.h for the conventions).
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 */
#include "sensors.h"

#include <math.h>
#include <time.h>

#include <robottools.h>

namespace {

/* Range-finder ray marching: the step is the current distance to the nearest main-track edge
 * (exact inside a segment: edges are lines or concentric arcs), clamped so that a ray cannot
 * jump over a thin off-track sliver (a hairpin's infield); the crossing is then refined by
 * bisection to about 1 mm. */
const double kMinStep = 0.2;
const double kMaxStep = 2.0;
const int kBisections = 11;

double normPi(double a) {
    while (a > M_PI) a -= 2.0 * M_PI;
    while (a < -M_PI) a += 2.0 * M_PI;
    return a;
}

/* distance from the point to the main-track edge measured across the track; < 0 outside */
inline double slack(const tTrkLocPos &p) {
    return 0.5 * p.seg->width - fabs(p.toMiddle);
}

/* distance from the start line along the track axis, from the car's local position */
double distFromStart(const tTrkLocPos &p) {
    const tTrackSeg *seg = p.seg;
    return seg->lgfromstart + (seg->type == TR_STR ? p.toStart : p.toStart * seg->radius);
}

}  // namespace

void ScrSensors::init(const double *track_angles_deg, double range) {
    for (int i = 0; i < PNB_N_TRACK; i++) angles_rad_[i] = track_angles_deg[i] * M_PI / 180.0;
    range_ = range;
    dist_raced_ = 0.0;
    prev_from_start_ = -1.0;
}

double ScrSensors::rangeFinder(const tCarElt *car, double rel_deg) const {
    /* finder angles are clockwise, TORCS yaw counter-clockwise */
    const double dir = car->_yaw - rel_deg * M_PI / 180.0;
    const double c = cos(dir), s = sin(dir);
    const double x0 = car->_pos_X, y0 = car->_pos_Y;
    tTrkLocPos p;
    RtTrackGlobal2Local(car->_trkPos.seg, (tdble)x0, (tdble)y0, &p, TR_LPOS_MAIN);
    if (slack(p) < 0.0) return -1.0;
    double inside = 0.0;
    while (inside < range_) {
        double step = slack(p);
        step = step < kMinStep ? kMinStep : (step > kMaxStep ? kMaxStep : step);
        double next = inside + step;
        if (next > range_) next = range_;
        tTrkLocPos q;
        RtTrackGlobal2Local(p.seg, (tdble)(x0 + c * next), (tdble)(y0 + s * next), &q,
                            TR_LPOS_MAIN);
        if (slack(q) < 0.0) {
            double lo = inside, hi = next;
            for (int k = 0; k < kBisections; k++) {
                const double mid = 0.5 * (lo + hi);
                tTrkLocPos m;
                RtTrackGlobal2Local(p.seg, (tdble)(x0 + c * mid), (tdble)(y0 + s * mid), &m,
                                    TR_LPOS_MAIN);
                if (slack(m) < 0.0) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            return 0.5 * (lo + hi);
        }
        inside = next;
        p = q;
    }
    return range_;
}

void ScrSensors::opponents(const tCarElt *car, const tSituation *s, double *out) const {
    for (int i = 0; i < PNB_N_OPPONENTS; i++) out[i] = range_;
    for (int i = 0; i < s->_ncars; i++) {
        const tCarElt *other = s->cars[i];
        if (other == car) continue;
        const double dx = other->_pos_X - car->_pos_X;
        const double dy = other->_pos_Y - car->_pos_Y;
        const double d = sqrt(dx * dx + dy * dy);
        if (!(d < range_)) continue;
        /* bearing relative to the car axis, clockwise positive, in [-180, 180) */
        double rel = normPi(car->_yaw - atan2(dy, dx)) * 180.0 / M_PI;
        if (rel >= 180.0) rel -= 360.0;
        int sector = (int)floor((rel + 180.0) / 10.0);
        if (sector < 0) sector = 0;
        if (sector >= PNB_N_OPPONENTS) sector = PNB_N_OPPONENTS - 1;
        if (d < out[sector]) out[sector] = d;
    }
}

void ScrSensors::update(tCarElt *car, tSituation *s, tTrack *track, double *v) {
    tTrkLocPos &tp = car->_trkPos;
    const double half = 0.5 * tp.seg->width;
    const double track_pos = tp.toMiddle / half;

    /* distRaced as SCR integrates it: along-track progress since the first tick */
    const double from_start = distFromStart(tp);
    if (prev_from_start_ >= 0.0) {
        double delta = from_start - prev_from_start_;
        if (delta > 0.5 * track->length) delta -= track->length;
        if (delta < -0.5 * track->length) delta += track->length;
        dist_raced_ += delta;
    }
    prev_from_start_ = from_start;

    v[V_ANGLE] = normPi(RtTrackSideTgAngleL(&tp) - car->_yaw);
    v[V_CUR_LAP_TIME] = car->_curLapTime;
    v[V_DAMAGE] = car->_dammage;
    v[V_DIST_FROM_START] = from_start;
    v[V_DIST_RACED] = dist_raced_;
    v[V_FUEL] = car->_fuel;
    v[V_GEAR] = car->_gear;
    v[V_LAST_LAP_TIME] = car->_lastLapTime;
    opponents(car, s, v + V_OPPONENTS);
    v[V_RACE_POS] = car->_pos;
    v[V_RPM] = car->_enginerpm * 10.0;
    v[V_SPEED_X] = car->_speed_x * 3.6;
    v[V_SPEED_Y] = car->_speed_y * 3.6;
    v[V_SPEED_Z] = car->_speed_z * 3.6;
    const bool on_track = fabs(track_pos) <= 1.0;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int i = 0; i < PNB_N_TRACK; i++) {
        v[V_TRACK + i] = on_track ? rangeFinder(car, angles_rad_[i] * 180.0 / M_PI) : -1.0;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    finder_s += (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
    v[V_TRACK_POS] = track_pos;
    for (int i = 0; i < PNB_N_WHEELS; i++) v[V_WHEEL_SPIN + i] = car->_wheelSpinVel(i);
    v[V_Z] = car->_pos_Z - RtTrackHeightL(&tp);
    v[V_TIME] = s->currentTime;
    v[V_LAPS] = car->_laps > 0 ? car->_laps - 1 : 0;
    v[V_POS_X] = car->_pos_X;
    v[V_POS_Y] = car->_pos_Y;
    v[V_YAW] = car->_yaw;
}

bool allFinite(const double *values, int n) {
    for (int i = 0; i < n; i++) {
        if (!std::isfinite(values[i])) return false;
    }
    return true;
}

bool carStateFinite(const tCarElt *car) {
    return std::isfinite(car->_pos_X) && std::isfinite(car->_pos_Y) &&
           std::isfinite(car->_pos_Z) && std::isfinite(car->_yaw) &&
           std::isfinite(car->_speed_x) && std::isfinite(car->_speed_y) &&
           car->_trkPos.seg != NULL;
}
