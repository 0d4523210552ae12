/*
 * pernnbot: scrlog.cpp -- SCR-style CSV log writer.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 */
#include "scrlog.h"

#include <stdio.h>

#include <charconv>
#include <cmath>

#include "protocol.h"

std::string scrCsvHeader() {
    /* Names and leading spaces as in the authors' CSVs (pernn.torcs.scr.COLUMNS is the same
     * list; an integration test compares the two). */
    std::string h = "Angle, CurrentLapTime, Damage, DistanceFromStart, DistanceCovered, FuelLevel,"
                    " Gear, LastLapTime, Opponent_1";
    for (int i = 2; i <= PNB_N_OPPONENTS; i++) h += ",Opponent_" + std::to_string(i);
    h += ",RacePosition, RPM, SpeedX, SpeedY, SpeedZ, Track_1";
    for (int i = 2; i <= PNB_N_TRACK; i++) h += ",Track_" + std::to_string(i);
    h += ",TrackPosition, WheelSpinVelocity_1";
    for (int i = 2; i <= PNB_N_WHEELS; i++) h += ",WheelSpinVelocity_" + std::to_string(i);
    h += ",Z, Acceleration,Braking,Clutch,Gear,Steering";
    return h;
}

bool ScrLog::open(const std::string &path) {
    close();
    path_ = path;
    f_ = fopen((path + ".part").c_str(), "w");
    if (!f_) return false;
    static char buf[1 << 16];
    setvbuf(f_, buf, _IOFBF, sizeof(buf));
    fprintf(f_, "%s\n", scrCsvHeader().c_str());
    rows_ = 0;
    return true;
}

void ScrLog::write(const double *v) {
    if (!f_) return;
    /* One row into a buffer, then one fwrite. std::to_chars with (general, 7) is specified to
     * give exactly printf's "%.7g" (and "%d" for the integers), at a fraction of the cost. */
    char line[PNB_N_CSV * 32];
    char *p = line, *end = line + sizeof(line);
    for (int i = 0; i < PNB_N_CSV; i++) {
        if (i) *p++ = ',';
        const bool integer = i == V_GEAR || i == V_RACE_POS || i == V_GEAR_CMD;
        if (integer) {
            p = std::to_chars(p, end, (int)v[i]).ptr;
        } else if (std::isfinite(v[i])) {
            p = std::to_chars(p, end, v[i], std::chars_format::general, 7).ptr;
        } else { /* as printf writes them */
            const char *t = std::isnan(v[i]) ? (std::signbit(v[i]) ? "-nan" : "nan")
                                             : (v[i] < 0 ? "-inf" : "inf");
            while (*t) *p++ = *t++;
        }
    }
    *p++ = '\n';
    fwrite(line, 1, p - line, f_);
    rows_++;
}

void ScrLog::close() {
    if (f_) {
        const bool ok = fclose(f_) == 0;
        f_ = NULL;
        const std::string part = path_ + ".part";
        if (!ok || rename(part.c_str(), path_.c_str()) != 0) {
            fprintf(stderr, "pernnbot: cannot complete the log %s\n", path_.c_str());
        }
    }
}
