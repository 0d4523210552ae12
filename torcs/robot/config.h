/*
 * pernnbot: config.h -- the per-episode settings, read from the file named by $PERNNBOT_CONFIG.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 *
 * The file is written by pernn.torcs.bridge for every episode: one "key = value" per line,
 * '#' starts a comment. Unknown keys are an error (a typo must not silently change a run).
 */
#ifndef PERNNBOT_CONFIG_H
#define PERNNBOT_CONFIG_H

#include <string>

#include "protocol.h"

struct BotConfig {
    /* bridge: send observations to 127.0.0.1:port and apply the replies (0 = no bridge) */
    int port = 0;
    double controller_timeout = 10.0; /* s of wall time to wait for a reply */

    /* SCR server: listen on 127.0.0.1:scr_port for an SCR client (0 = no SCR; exclusive with
     * port). Synchronous by default: each tick waits for the client's action, for at most
     * controller_timeout. scr_realtime = 1 is SCR's behaviour: wait scr_tick_timeout, then
     * drive on with the last action (the episode ends after controller_timeout of silence). */
    int scr_port = 0;
    int scr_realtime = 0;
    double scr_tick_timeout = 0.01; /* s, SCR's 10 ms */
    double scr_wait = 0.0;          /* s to wait for the client's identification (0 = for ever) */

    /* host: drive with a stock robot's module (empty = none), e.g. berniw index 3 */
    std::string host_lib;   /* path of the stock robot's .so */
    std::string host_module; /* its module name = the entry symbol, e.g. "berniw" */
    int host_index = 1;

    /* outputs */
    std::string log_csv;    /* SCR-style CSV log, one row per tick (empty = none) */
    std::string summary;    /* key = value summary written when the episode ends */

    /* sensors */
    double track_angles[PNB_N_TRACK];
    double range = 200.0;

    /* episode ends (checked once the race has started) */
    double offtrack_trackpos = 1.0;
    int offtrack_ticks = 1;
    double max_damage = 5000.0;
    double stuck_seconds = 20.0;   /* 0 = no stuck check */
    double max_distance = 1e12;    /* m of distRaced */
    double max_time = 1e12;        /* s of simulated race time */

    /* host mode only: AR(1) steering noise added to the applied command (labels stay clean) */
    double steer_noise_std = 0.0;
    double steer_noise_tau = 0.5; /* s */
    unsigned long seed = 0;

    BotConfig();
    /* Parse a config file; on failure return false and set error. */
    bool load(const char *path, std::string &error);
};

#endif
