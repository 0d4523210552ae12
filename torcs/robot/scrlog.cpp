/*
 * pernnbot: scrlog.cpp -- SCR-style CSV log writer.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 */
#include "scrlog.h"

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
    f_ = fopen(path.c_str(), "w");
    if (!f_) return false;
    static char buf[1 << 16];
    setvbuf(f_, buf, _IOFBF, sizeof(buf));
    fprintf(f_, "%s\n", scrCsvHeader().c_str());
    rows_ = 0;
    return true;
}

void ScrLog::write(const double *v) {
    if (!f_) return;
    for (int i = 0; i < PNB_N_CSV; i++) {
        const bool integer = i == V_GEAR || i == V_RACE_POS || i == V_GEAR_CMD;
        if (integer) {
            fprintf(f_, i ? ",%d" : "%d", (int)v[i]);
        } else {
            fprintf(f_, i ? ",%.7g" : "%.7g", v[i]);
        }
    }
    fputc('\n', f_);
    rows_++;
}

void ScrLog::close() {
    if (f_) {
        fclose(f_);
        f_ = NULL;
    }
}
