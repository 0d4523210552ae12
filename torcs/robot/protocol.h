/*
 * pernnbot: a TORCS 1.3.7 robot that bridges SCR-style sensors and actions to Python.
 * protocol.h: the wire format between the robot and pernn.torcs.bridge (mirrored there).
 *
 * Copyright (C) 2026 the pernn authors
 *
 * This program is free software; you can redistribute it and/or modify it under the terms of
 * the GNU General Public License as published by the Free Software Foundation; either version 2
 * of the License, or (at your option) any later version. See COPYING in this folder.
 *
 * One UDP datagram per robot tick (every 0.02 s of simulated time), 127.0.0.1 only, all
 * numbers little-endian:
 *
 *   robot -> Python   ObsMsg: "PNB1", uint32 seq, int32 event, int32 status,
 *                             double values[PNB_N_VALUES]
 *   Python -> robot   ActMsg: "PNA1", uint32 seq (echo), int32 meta, int32 gear,
 *                             double steer, accel, brake, clutch
 *
 * event PNB_EVENT_OBS expects exactly one ActMsg with the same seq; PNB_EVENT_END carries the
 * final state and the status code, and expects no reply.
 */
#ifndef PERNNBOT_PROTOCOL_H
#define PERNNBOT_PROTOCOL_H

#include <stdint.h>

#define PNB_OBS_MAGIC "PNB1"
#define PNB_ACT_MAGIC "PNA1"

/* values[]: the 79 columns of the SCR-style CSV log, in order, then extras. */
enum {
    V_ANGLE = 0,         /* rad, track axis minus car heading, + = car points right of axis */
    V_CUR_LAP_TIME = 1,  /* s, negative before the start */
    V_DAMAGE = 2,        /* TORCS damage points */
    V_DIST_FROM_START = 3, /* m along the track from the start line */
    V_DIST_RACED = 4,    /* m covered since the first tick (SCR definition) */
    V_FUEL = 5,          /* l */
    V_GEAR = 6,          /* -1 reverse, 0 neutral, 1..6 */
    V_LAST_LAP_TIME = 7, /* s */
    V_OPPONENTS = 8,     /* 36 x m, sector i covers [-180+10i, -170+10i) deg clockwise, 200 = none */
    V_RACE_POS = 44,
    V_RPM = 45,          /* SCR "rpm": TORCS engine speed (rad/s) x 10 */
    V_SPEED_X = 46,      /* km/h, car frame: forward */
    V_SPEED_Y = 47,      /* km/h, car frame: left */
    V_SPEED_Z = 48,      /* km/h, car frame: up */
    V_TRACK = 49,        /* 19 x m to the main-track edge along each finder, -1 when off track */
    V_TRACK_POS = 68,    /* toMiddle / (width/2), + = left, +-1 = edge of the main track */
    V_WHEEL_SPIN = 69,   /* 4 x rad/s: front right, front left, rear right, rear left */
    V_Z = 73,            /* m, car centre of gravity above the track surface */
    V_ACCEL = 74,        /* action of this tick (logged label): accel [0,1] */
    V_BRAKE = 75,        /* brake [0,1] */
    V_CLUTCH = 76,       /* clutch [0,1] */
    V_GEAR_CMD = 77,     /* gear command */
    V_STEER = 78,        /* steer [-1,1], + = left, normalised by the steer lock */
    PNB_N_CSV = 79,      /* end of the CSV columns */
    V_TIME = 79,         /* s, simulated race time (negative before the start) */
    V_LAPS = 80,         /* laps completed */
    V_POS_X = 81,        /* m, world frame */
    V_POS_Y = 82,
    V_YAW = 83,          /* rad, counter-clockwise */
    V_PREV_APPLIED = 84, /* the action the car got at the previous tick, in the order of
                            V_ACCEL..V_STEER (with noise or a Python controller it differs
                            from the logged label); NaN on the first tick */
    PNB_N_VALUES = 89
};

enum { PNB_N_OPPONENTS = 36, PNB_N_TRACK = 19, PNB_N_WHEELS = 4 };

enum {
    PNB_EVENT_OBS = 0,
    PNB_EVENT_END = 1
};

/* Episode status codes (pernn.torcs.bridge.Status mirrors them). */
enum {
    ST_RUNNING = 0,
    ST_FINISHED = 1,          /* completed the race's laps */
    ST_LEFT_TRACK = 2,        /* |trackPos| > limit for N consecutive ticks */
    ST_DAMAGED = 3,           /* damage above the limit */
    ST_MAX_DISTANCE = 4,
    ST_MAX_TIME = 5,
    ST_STUCK = 6,             /* no progress for stuck_seconds */
    ST_STOPPED = 7,           /* meta stop from the controller */
    ST_RESTART = 8,           /* meta restart from the controller (SCR's meta 1) */
    ST_NON_FINITE = 9,        /* NaN/inf car state (e.g. spawned inside another car) */
    ST_CONTROLLER_TIMEOUT = 10, /* no action within controller_timeout seconds */
    ST_RACE_ENDED = 11,       /* TORCS ended the race for another reason (e.g. elimination) */
    ST_CONFIG_ERROR = 12,     /* bad PERNNBOT_CONFIG; see the reason in the summary */
    ST_EXPERT_CRASHED = 13    /* the hosted robot faulted (signal caught); the episode ends */
};

enum {
    META_DRIVE = 0,
    META_RESTART = 1,
    META_STOP = 2
};

#define GEAR_AUTO 100 /* ActMsg.gear: let the robot shift (rpm thresholds) */

#pragma pack(push, 1)
struct ObsMsg {
    char magic[4];
    uint32_t seq;
    int32_t event;
    int32_t status;
    double values[PNB_N_VALUES];
};

struct ActMsg {
    char magic[4];
    uint32_t seq;
    int32_t meta;
    int32_t gear;
    double steer;
    double accel;
    double brake;
    double clutch;
};
#pragma pack(pop)

#endif
