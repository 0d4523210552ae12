/*
 * pernnbot: a TORCS 1.3.7 robot that exposes SCR-compatible sensors and actions to Python
 * (bridge mode), serves any SCR client over the SCR text protocol (SCR mode), records a stock
 * robot driving (host mode), or a bridge/SCR mode with a hosted stock robot as labeller.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 *
 * Per robot tick (every 0.02 s of simulated time):
 *   1. end the episode if the car state is not finite or TORCS finished/eliminated the car;
 *   2. compute the SCR sensors (sensors.h);
 *   3. host mode: let the stock robot drive; its controls are the expert's action;
 *   4. bridge mode: send the sensors (+ expert action) to Python, apply the reply;
 *      SCR mode: send the SCR sensor message to the client, apply its action (scrserver.h);
 *      host mode without bridge: apply the expert's action (+ optional steering noise);
 *   5. append the SCR CSV row (sensors, logged action);
 *   6. check the episode ends: left track, damaged, stuck, distance or time limit, meta stop.
 * An episode ends by marking every car finished, which makes the race engine end the race
 * (TORCS has no other way for a robot to stop a race); then the robot writes its summary.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <random>
#include <string>

#include <car.h>
#include <raceman.h>
#include <robot.h>
#include <robottools.h>
#include <tgf.h>
#include <track.h>

#include "bridge.h"
#include "config.h"
#include "host.h"
#include "protocol.h"
#include "scrlog.h"
#include "scrserver.h"
#include "sensors.h"

namespace {

const double kTick = 0.02; /* RCM_MAX_DT_ROBOTS */

const char *statusName(int status) {
    switch (status) {
        case ST_RUNNING: return "running";
        case ST_FINISHED: return "finished";
        case ST_LEFT_TRACK: return "left track";
        case ST_DAMAGED: return "damaged";
        case ST_MAX_DISTANCE: return "max distance";
        case ST_MAX_TIME: return "max time";
        case ST_STUCK: return "stuck";
        case ST_STOPPED: return "stopped";
        case ST_RESTART: return "restart";
        case ST_NON_FINITE: return "non-finite state";
        case ST_CONTROLLER_TIMEOUT: return "controller timeout";
        case ST_RACE_ENDED: return "race ended";
        case ST_CONFIG_ERROR: return "config error";
        case ST_EXPERT_CRASHED: return "expert crashed";
        default: return "unknown";
    }
}

double wallClock() {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* Everything about the one episode this process runs. */
struct Episode {
    BotConfig cfg;
    bool cfg_ok = false;
    std::string cfg_error;

    tTrack *track = NULL;
    ScrSensors sensors;
    ScrLog log;
    Bridge bridge;
    ScrServer scr;
    ScrAction scr_act;      /* the client's last action (applied again when it is late) */
    bool scr_extras = false;
    double focus_ready = -1e18; /* race time from which a focus reading may be given */
    double scr_silent_since = -1.0; /* wall time of the last datagram (real-time mode) */
    long scr_late = 0, scr_empty = 0, scr_partial = 0, scr_malformed = 0, scr_clipped = 0;
    HostedRobot host;

    double values[PNB_N_VALUES];
    uint32_t seq = 0;
    long ticks = 0;
    bool ended = false;
    bool summary_written = false;
    int status = ST_RUNNING;
    std::string reason;

    int offtrack_run = 0;
    long offtrack_total = 0;
    double max_abs_trackpos = 0.0;
    double best_progress = -1e18;
    double last_progress_time = 0.0;

    std::mt19937_64 rng;
    double noise = 0.0;

    double wall_start = 0.0;

    /* wall time spent per part of the tick (the profile in the summary) */
    double t_drive = 0.0, t_sensors = 0.0, t_host = 0.0, t_link = 0.0, t_log = 0.0;
};

Episode *ep = NULL;

void writeSummary() {
    if (ep->summary_written || ep->cfg.summary.empty()) return;
    ep->summary_written = true;
    const std::string tmp = ep->cfg.summary + ".tmp";
    FILE *f = fopen(tmp.c_str(), "w");
    if (!f) {
        fprintf(stderr, "pernnbot: cannot write summary %s\n", tmp.c_str());
        return;
    }
    const double *v = ep->values;
    const double wall = wallClock() - ep->wall_start;
    fprintf(f, "status = %d\n", ep->status);
    fprintf(f, "status_name = %s\n", statusName(ep->status));
    fprintf(f, "reason = %s\n", ep->reason.c_str());
    fprintf(f, "ticks = %ld\n", ep->ticks);
    fprintf(f, "rows = %ld\n", ep->log.rows());
    fprintf(f, "time = %.3f\n", v[V_TIME]);
    fprintf(f, "laps = %d\n", (int)v[V_LAPS]);
    fprintf(f, "dist_raced = %.3f\n", v[V_DIST_RACED]);
    fprintf(f, "dist_from_start = %.3f\n", v[V_DIST_FROM_START]);
    fprintf(f, "damage = %.0f\n", v[V_DAMAGE]);
    fprintf(f, "track_pos = %.5f\n", v[V_TRACK_POS]);
    fprintf(f, "max_abs_track_pos = %.5f\n", ep->max_abs_trackpos);
    fprintf(f, "offtrack_ticks = %ld\n", ep->offtrack_total);
    fprintf(f, "race_pos = %d\n", (int)v[V_RACE_POS]);
    fprintf(f, "wall_s = %.4f\n", wall);
    fprintf(f, "track = %s\n", ep->track ? ep->track->internalname : "");
    fprintf(f, "track_length = %.3f\n", ep->track ? ep->track->length : 0.0);
    fprintf(f, "track_width = %.3f\n", ep->track ? ep->track->width : 0.0);
    fprintf(f, "robot_drive_s = %.4f\n", ep->t_drive);
    fprintf(f, "robot_sensors_s = %.4f\n", ep->t_sensors);
    fprintf(f, "robot_finders_s = %.4f\n", ep->sensors.finder_s);
    fprintf(f, "robot_host_s = %.4f\n", ep->t_host);
    fprintf(f, "robot_link_s = %.4f\n", ep->t_link);
    fprintf(f, "robot_log_s = %.4f\n", ep->t_log);
    if (ep->cfg.scr_port > 0) {
        fprintf(f, "scr_port = %d\n", ep->cfg.scr_port);
        fprintf(f, "scr_late_ticks = %ld\n", ep->scr_late);
        fprintf(f, "scr_unusable_actions = %ld\n", ep->scr_empty);
        fprintf(f, "scr_partial_actions = %ld\n", ep->scr_partial);
        fprintf(f, "scr_malformed_actions = %ld\n", ep->scr_malformed);
        fprintf(f, "scr_clipped_actions = %ld\n", ep->scr_clipped);
        fprintf(f, "scr_foreign_datagrams = %ld\n", ep->scr.foreign_datagrams);
    }
    fclose(f);
    rename(tmp.c_str(), ep->cfg.summary.c_str());
}

/* Tell the SCR client the race is over. A client that asked for the extras (pernn's own) first
 * gets the final state with the status, as the binary bridge's end message carries them. */
void scrSendEnd(int status) {
    if (ep->scr_extras) {
        const double none[5] = {-1.0, -1.0, -1.0, -1.0, -1.0};
        ep->scr.send(scrSensorMessage(ep->values, none, true) + "(pernnEnd " +
                     std::to_string(status) + ")");
    }
    ep->scr.send(status == ST_RESTART ? "***restart***" : "***shutdown***");
}

/* Stop the episode: mark every car finished so that the race engine ends the race. */
void endEpisode(tCarElt *car, tSituation *s, int status, const std::string &reason) {
    if (ep->ended) return;
    ep->ended = true;
    ep->status = status;
    ep->reason = reason;
    ep->values[V_LAPS] = car->_laps > 0 ? car->_laps - 1 : 0;
    for (int i = 0; i < s->_ncars; i++) s->cars[i]->_state |= RM_CAR_STATE_FINISH;
    if (ep->bridge.isOpen()) ep->bridge.sendEnd(ep->seq + 1, status, ep->values);
    if (ep->scr.isOpen()) scrSendEnd(status);
    ep->log.close();
    writeSummary();
    const double wall = wallClock() - ep->wall_start;
    fprintf(stderr,
            "pernnbot: END status=%s reason=\"%s\" ticks=%ld t=%.2f distRaced=%.1f damage=%.0f "
            "wall=%.3fs (%.0f ticks/s)\n",
            statusName(status), reason.c_str(), ep->ticks, ep->values[V_TIME],
            ep->values[V_DIST_RACED], ep->values[V_DAMAGE], wall,
            wall > 0 ? ep->ticks / wall : 0.0);
}

int autoGear(const tCarElt *car) {
    int g = car->_gear;
    if (g < 1) return 1;
    const double red = car->_enginerpmRedLine;
    if (car->_enginerpm > 0.92 * red && g < car->_gearNb - 2) return g + 1;
    if (car->_enginerpm < 0.45 * red && g > 1) return g - 1;
    return g;
}

/* The action columns of the log hold the commands the car got (no expert hosted). */
void logApplied(const tCarElt *car, double *v) {
    v[V_ACCEL] = car->_accelCmd;
    v[V_BRAKE] = car->_brakeCmd;
    v[V_CLUTCH] = car->_clutchCmd;
    v[V_GEAR_CMD] = car->_gearCmd;
    v[V_STEER] = car->_steerCmd;
}

/* Log the first few occurrences of an SCR input problem, then only count it. */
void scrWarn(long count, const char *what, const std::string &detail) {
    if (count <= 5) {
        fprintf(stderr, "pernnbot: scr: tick %ld: %s%s%s\n", ep->ticks, what,
                detail.empty() ? "" : ": ", detail.c_str());
    }
    if (count == 5) fprintf(stderr, "pernnbot: scr: (further ones only counted in the summary)\n");
}

/* The 5 SCR focus readings: range finders at focus-2 .. focus+2 degrees, given at most once
 * per second of race time and only on the main track; -1 otherwise (as SCR). */
void focusReadings(const tCarElt *car, const double *v, double *focus) {
    for (int i = 0; i < 5; i++) focus[i] = -1.0;
    const double f = ep->scr_act.focus;
    if (!(fabs(f) <= 90.0) || fabs(v[V_TRACK_POS]) > 1.0 || v[V_TIME] < ep->focus_ready) return;
    for (int i = 0; i < 5; i++) focus[i] = ep->sensors.rangeFinder(car, f + i - 2.0);
    ep->focus_ready = v[V_TIME] + 1.0;
}

/* Send this tick's SCR message and apply the client's answer (or its last action when it is
 * late in real-time mode). False when the client stayed silent for controller_timeout. */
bool scrExchange(tCarElt *car, tSituation *s, const double *v, int &meta, std::string &error) {
    const BotConfig &c = ep->cfg;
    double focus[5];
    focusReadings(car, v, focus);
    ep->scr.send(scrSensorMessage(v, focus, ep->scr_extras));
    std::string text;
    const double wait = c.scr_realtime ? c.scr_tick_timeout : c.controller_timeout;
    const int r = ep->scr.receive(wait, text, error);
    if (r < 0) return false;
    const double now = wallClock();
    if (ep->scr_silent_since < 0.0) ep->scr_silent_since = now;
    if (r == 0) {
        if (!c.scr_realtime || now - ep->scr_silent_since >= c.controller_timeout) {
            char buf[160];
            snprintf(buf, sizeof(buf), "no action from the SCR client within %g s",
                     c.controller_timeout);
            error = buf;
            return false;
        }
        scrWarn(++ep->scr_late, "no action in time, the last one is applied again", "");
    } else {
        ep->scr_silent_since = now;
        ScrActionProblems pr;
        parseScrAction(text.c_str(), ep->scr_act, pr);
        if (!pr.any_field) {
            scrWarn(++ep->scr_empty, "not an action, the last one is applied again",
                    text.substr(0, 60));
        } else {
            if (!pr.missing.empty()) {
                scrWarn(++ep->scr_partial, "fields missing, their last values are kept",
                        pr.missing);
            }
            if (!pr.malformed.empty()) {
                scrWarn(++ep->scr_malformed, "malformed fields, their last values are kept",
                        pr.malformed + " in " + text.substr(0, 60));
            }
            if (!pr.clipped.empty()) {
                scrWarn(++ep->scr_clipped, "out of range, clipped", pr.clipped);
            }
        }
    }
    const ScrAction &a = ep->scr_act;
    car->_steerCmd = (tdble)a.steer;
    car->_accelCmd = (tdble)a.accel;
    car->_brakeCmd = (tdble)a.brake;
    car->_clutchCmd = (tdble)a.clutch;
    car->_gearCmd = a.gear == GEAR_AUTO ? autoGear(car) : a.gear;
    meta = a.meta;
    (void)s;
    return true;
}

void checkEnds(tCarElt *car, tSituation *s, int meta) {
    const BotConfig &c = ep->cfg;
    const double *v = ep->values;
    char buf[256];
    if (meta == META_STOP) {
        endEpisode(car, s, ST_STOPPED, "stop requested by the controller");
        return;
    }
    if (meta == META_RESTART) {
        endEpisode(car, s, ST_RESTART, "restart requested by the controller");
        return;
    }
    if (v[V_TIME] < 0.0) return; /* cars are held on the grid until the start */
    const double tp = fabs(v[V_TRACK_POS]);
    if (tp > ep->max_abs_trackpos) ep->max_abs_trackpos = tp;
    if (tp > c.offtrack_trackpos) {
        ep->offtrack_run++;
        ep->offtrack_total++;
    } else {
        ep->offtrack_run = 0;
    }
    if (ep->offtrack_run >= c.offtrack_ticks) {
        snprintf(buf, sizeof(buf), "|trackPos| %.3f > %g for %d ticks at distRaced %.1f m", tp,
                 c.offtrack_trackpos, ep->offtrack_run, v[V_DIST_RACED]);
        endEpisode(car, s, ST_LEFT_TRACK, buf);
        return;
    }
    if (v[V_DAMAGE] > c.max_damage) {
        snprintf(buf, sizeof(buf), "damage %.0f > %g at distRaced %.1f m", v[V_DAMAGE],
                 c.max_damage, v[V_DIST_RACED]);
        endEpisode(car, s, ST_DAMAGED, buf);
        return;
    }
    if (v[V_DIST_RACED] >= c.max_distance) {
        snprintf(buf, sizeof(buf), "distRaced %.1f m >= %g m", v[V_DIST_RACED], c.max_distance);
        endEpisode(car, s, ST_MAX_DISTANCE, buf);
        return;
    }
    if (v[V_TIME] >= c.max_time) {
        snprintf(buf, sizeof(buf), "race time %.2f s >= %g s", v[V_TIME], c.max_time);
        endEpisode(car, s, ST_MAX_TIME, buf);
        return;
    }
    if (v[V_DIST_RACED] > ep->best_progress + 1.0) {
        ep->best_progress = v[V_DIST_RACED];
        ep->last_progress_time = v[V_TIME];
    } else if (c.stuck_seconds > 0 && v[V_TIME] - ep->last_progress_time > c.stuck_seconds) {
        snprintf(buf, sizeof(buf), "less than 1 m of progress in %g s at distRaced %.1f m",
                 c.stuck_seconds, v[V_DIST_RACED]);
        endEpisode(car, s, ST_STUCK, buf);
    }
}

/* ---------------------------------------------------------------- robot interface */

void newTrack(int index, tTrack *track, void *carHandle, void **carParmHandle, tSituation *s) {
    (void)index;
    ep->track = track;
    *carParmHandle = NULL; /* default car set-up unless a hosted robot brings its own */
    if (!ep->cfg_ok) return;
    if (!ep->cfg.host_lib.empty()) {
        std::string error;
        if (!ep->host.load(ep->cfg.host_lib, ep->cfg.host_module, ep->cfg.host_index, error)) {
            ep->cfg_ok = false;
            ep->cfg_error = "host robot: " + error;
            return;
        }
        ep->host.newTrack(track, carHandle, carParmHandle, s);
    }
}

void newRace(int index, tCarElt *car, tSituation *s) {
    (void)index;
    ep->wall_start = wallClock();
    memset(ep->values, 0, sizeof(ep->values));
    if (!ep->cfg_ok) return;
    const BotConfig &c = ep->cfg;
    ep->sensors.init(c.track_angles, c.range);
    ep->rng.seed(c.seed);
    if (!c.log_csv.empty() && !ep->log.open(c.log_csv)) {
        ep->cfg_ok = false;
        ep->cfg_error = "cannot open log " + c.log_csv + ": " + strerror(errno);
        return;
    }
    if (c.port > 0) {
        std::string error;
        if (!ep->bridge.open(c.port, c.controller_timeout, error)) {
            ep->cfg_ok = false;
            ep->cfg_error = "bridge: " + error;
            return;
        }
    }
    if (c.scr_port > 0) {
        std::string error;
        if (!ep->scr.open(c.scr_port, error)) {
            ep->cfg_ok = false;
            ep->cfg_error = "SCR server: " + error;
            return;
        }
        fprintf(stderr, "pernnbot: scr: waiting for a client on 127.0.0.1:%d\n", c.scr_port);
        fflush(stderr);
        double angles[PNB_N_TRACK];
        if (!ep->scr.waitForClient(c.scr_wait, angles, ep->scr_extras, error)) {
            ep->cfg_ok = false;
            ep->cfg_error = "SCR server: " + error;
            return;
        }
        ep->sensors.init(angles, c.range);
        std::string fan;
        for (int i = 0; i < PNB_N_TRACK; i++) {
            char one[32];
            snprintf(one, sizeof(one), i ? " %g" : "%g", angles[i]);
            fan += one;
        }
        fprintf(stderr, "pernnbot: scr: client identified (%s), finder angles %s%s\n",
                c.scr_realtime ? "real time" : "synchronous", fan.c_str(),
                ep->scr_extras ? ", with extras" : "");
    }
    if (ep->host.loaded()) ep->host.newRace(car, s);
    fprintf(stderr, "pernnbot: newRace track=%s length=%.1f width=%.1f cars=%d port=%d host=%s\n",
            ep->track ? ep->track->internalname : "?", ep->track ? ep->track->length : 0.0,
            ep->track ? ep->track->width : 0.0, s->_ncars, c.port,
            c.host_module.empty() ? "-" : c.host_module.c_str());
}

void driveTick(tCarElt *car, tSituation *s);

void drive(int index, tCarElt *car, tSituation *s) {
    (void)index;
    const double t0 = wallClock();
    driveTick(car, s);
    ep->t_drive += wallClock() - t0;
}

void driveTick(tCarElt *car, tSituation *s) {
    if (ep->ended) { /* the race engine runs on for a moment after the end */
        memset(&car->ctrl, 0, sizeof(tCarCtrl));
        car->_brakeCmd = 1.0;
        car->_gearCmd = car->_gear;
        for (int i = 0; i < s->_ncars; i++) s->cars[i]->_state |= RM_CAR_STATE_FINISH;
        return;
    }
    if (!ep->cfg_ok) {
        fprintf(stderr, "pernnbot: config error: %s\n", ep->cfg_error.c_str());
        endEpisode(car, s, ST_CONFIG_ERROR, ep->cfg_error);
        return;
    }
    if (!carStateFinite(car)) { /* never ray-cast from NaN: it would loop */
        endEpisode(car, s, ST_NON_FINITE, "non-finite car position or speed");
        return;
    }
    if (car->_state & RM_CAR_STATE_FINISH) { /* set by the race engine, not by us */
        const int laps = car->_laps - 1;
        if (laps >= s->_totLaps) {
            endEpisode(car, s, ST_FINISHED, "completed " + std::to_string(laps) + " laps");
        } else {
            endEpisode(car, s, ST_RACE_ENDED,
                       "race over after " + std::to_string(laps) + " of " +
                           std::to_string(s->_totLaps) + " laps (the leader finished)");
        }
        return;
    }
    if (car->_state & RM_CAR_STATE_ELIMINATED) {
        endEpisode(car, s, ST_RACE_ENDED, "eliminated by the race engine");
        return;
    }

    double *v = ep->values;
    if (ep->ticks == 0) {
        for (int i = 0; i < 5; i++) v[V_PREV_APPLIED + i] = NAN;
    } else {
        v[V_PREV_APPLIED + 0] = clip(car->_accelCmd, 0.0, 1.0);
        v[V_PREV_APPLIED + 1] = clip(car->_brakeCmd, 0.0, 1.0);
        v[V_PREV_APPLIED + 2] = clip(car->_clutchCmd, 0.0, 1.0);
        v[V_PREV_APPLIED + 3] = car->_gearCmd;
        v[V_PREV_APPLIED + 4] = clip(car->_steerCmd, -1.0, 1.0);
    }
    double t = wallClock();
    ep->sensors.update(car, s, ep->track, v);
    ep->t_sensors += wallClock() - t;
    if (!allFinite(v, PNB_N_CSV - 5)) {
        endEpisode(car, s, ST_NON_FINITE, "non-finite sensor value");
        return;
    }
    ep->ticks++;
    ep->seq++;

    /* the expert's action (host mode) */
    const bool hosted = ep->host.loaded();
    if (hosted) {
        t = wallClock();
        const int fault = ep->host.drive(car, s);
        ep->t_host += wallClock() - t;
        if (fault != 0) {
            ep->ticks--; /* this tick never reached the controller or the log */
            ep->seq--;
            endEpisode(car, s, ST_EXPERT_CRASHED,
                       "the hosted expert " + ep->cfg.host_module + " faulted (signal " +
                           std::to_string(fault) + ") at tick " + std::to_string(ep->ticks) +
                           "; its action for this tick is unknown, the tick is not logged");
            return;
        }
        /* the simulator clamps the commands to these ranges; log what it applies */
        v[V_ACCEL] = clip(car->_accelCmd, 0.0, 1.0);
        v[V_BRAKE] = clip(car->_brakeCmd, 0.0, 1.0);
        v[V_CLUTCH] = clip(car->_clutchCmd, 0.0, 1.0);
        v[V_GEAR_CMD] = car->_gearCmd;
        v[V_STEER] = clip(car->_steerCmd, -1.0, 1.0);
    } else {
        v[V_ACCEL] = v[V_BRAKE] = v[V_CLUTCH] = v[V_GEAR_CMD] = v[V_STEER] = NAN;
        memset(&car->ctrl, 0, sizeof(tCarCtrl));
        car->_gearCmd = car->_gear;
    }

    int meta = META_DRIVE;
    t = wallClock();
    if (ep->scr.isOpen()) {
        std::string error;
        if (!scrExchange(car, s, v, meta, error)) {
            endEpisode(car, s, ST_CONTROLLER_TIMEOUT, error);
            return;
        }
        if (!hosted) logApplied(car, v); /* the logged action is the applied one */
    } else if (ep->bridge.isOpen()) {
        ActMsg act;
        std::string error;
        if (!ep->bridge.exchange(ep->seq, ST_RUNNING, v, act, error)) {
            endEpisode(car, s, ST_CONTROLLER_TIMEOUT, error);
            return;
        }
        car->_steerCmd = (tdble)clip(act.steer, -1.0, 1.0);
        car->_accelCmd = (tdble)clip(act.accel, 0.0, 1.0);
        car->_brakeCmd = (tdble)clip(act.brake, 0.0, 1.0);
        car->_clutchCmd = (tdble)clip(act.clutch, 0.0, 1.0);
        car->_gearCmd = act.gear == GEAR_AUTO ? autoGear(car) : (int)clip(act.gear, -1, 7);
        meta = act.meta;
        if (!hosted) logApplied(car, v); /* the logged action is the applied one */
    } else if (ep->cfg.steer_noise_std > 0.0 && v[V_TIME] >= 0.0) {
        /* DART-style perturbation: the car gets expert + noise, the log keeps the expert */
        const double a = exp(-kTick / ep->cfg.steer_noise_tau);
        std::normal_distribution<double> gauss(0.0, 1.0);
        ep->noise = a * ep->noise + sqrt(1.0 - a * a) * ep->cfg.steer_noise_std * gauss(ep->rng);
        car->_steerCmd = (tdble)clip(v[V_STEER] + ep->noise, -1.0, 1.0);
    }

    ep->t_link += wallClock() - t; /* includes the controller's time to answer */
    t = wallClock();
    ep->log.write(v);
    ep->t_log += wallClock() - t;
    checkEnds(car, s, meta);
}

int pitCmd(int index, tCarElt *car, tSituation *s) {
    (void)index;
    return ep->host.loaded() ? ep->host.pitCmd(car, s) : ROB_PIT_IM;
}

void endRace(int index, tCarElt *car, tSituation *s) {
    (void)index;
    if (ep->host.loaded()) ep->host.endRace(car, s);
}

void shutdownRobot(int index) {
    (void)index;
    if (!ep) return;
    if (!ep->ended) { /* TORCS ended the race without telling the robot */
        ep->ended = true;
        ep->status = ep->cfg_ok ? ST_RACE_ENDED : ST_CONFIG_ERROR;
        ep->reason = ep->cfg_ok ? "the race engine ended the race" : ep->cfg_error;
        if (ep->bridge.isOpen()) ep->bridge.sendEnd(ep->seq + 1, ep->status, ep->values);
        if (ep->scr.isOpen()) scrSendEnd(ep->status);
        ep->log.close();
        writeSummary();
    }
    ep->host.shutdown();
    ep->bridge.close();
    ep->scr.close();
}

int initRobot(int index, void *pt) {
    tRobotItf *itf = (tRobotItf *)pt;
    itf->rbNewTrack = newTrack;
    itf->rbNewRace = newRace;
    itf->rbDrive = drive;
    itf->rbPitCmd = pitCmd;
    itf->rbEndRace = endRace;
    itf->rbShutdown = shutdownRobot;
    itf->index = index;
    return 0;
}

}  // namespace

/* Module entry: the name must equal the .so file's base name. One robot, index 0. */
extern "C" int pernnbot(tModInfo *modInfo) {
    memset(modInfo, 0, MAX_MOD_ITF * sizeof(tModInfo));
    modInfo[0].name = strdup("pernnbot");
    modInfo[0].desc = strdup("pernn SCR bridge / expert recorder");
    modInfo[0].fctInit = initRobot;
    modInfo[0].gfId = ROB_IDENT;
    modInfo[0].index = 0;

    if (!ep) ep = new Episode();
    const char *path = getenv("PERNNBOT_CONFIG");
    if (!path || !*path) {
        ep->cfg_error = "PERNNBOT_CONFIG is not set";
    } else {
        ep->cfg_ok = ep->cfg.load(path, ep->cfg_error);
    }
    if (!ep->cfg_ok) fprintf(stderr, "pernnbot: config error: %s\n", ep->cfg_error.c_str());
    return 0;
}
