/*
 * pernnbot: config.cpp -- parse the per-episode "key = value" settings file.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 */
#include "config.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>

#include <sstream>

BotConfig::BotConfig() {
    for (int i = 0; i < PNB_N_TRACK; i++) track_angles[i] = -90.0 + 10.0 * i;
}

static std::string trim(const std::string &s) {
    size_t a = s.find_first_not_of(" \t\r\n");
    if (a == std::string::npos) return "";
    size_t b = s.find_last_not_of(" \t\r\n");
    return s.substr(a, b - a + 1);
}

static bool toDouble(const std::string &v, double &out) {
    char *end = NULL;
    errno = 0;
    out = strtod(v.c_str(), &end);
    return errno == 0 && end != v.c_str() && *end == '\0';
}

static bool toLong(const std::string &v, long &out) {
    char *end = NULL;
    errno = 0;
    out = strtol(v.c_str(), &end, 10);
    return errno == 0 && end != v.c_str() && *end == '\0';
}

bool BotConfig::load(const char *path, std::string &error) {
    FILE *f = fopen(path, "r");
    if (!f) {
        error = std::string("cannot open config file ") + path;
        return false;
    }
    char buf[4096];
    int lineno = 0;
    bool ok = true;
    while (ok && fgets(buf, sizeof(buf), f)) {
        lineno++;
        std::string line(buf);
        size_t hash = line.find('#');
        if (hash != std::string::npos) line = line.substr(0, hash);
        line = trim(line);
        if (line.empty()) continue;
        size_t eq = line.find('=');
        if (eq == std::string::npos) {
            error = "line " + std::to_string(lineno) + ": expected key = value";
            ok = false;
            break;
        }
        std::string key = trim(line.substr(0, eq));
        std::string val = trim(line.substr(eq + 1));
        long l = 0;
        bool good = true;
        if (key == "port") {
            good = toLong(val, l) && l >= 0 && l < 65536;
            port = (int)l;
        } else if (key == "controller_timeout") {
            good = toDouble(val, controller_timeout) && controller_timeout > 0;
        } else if (key == "scr_port") {
            good = toLong(val, l) && l >= 0 && l < 65536;
            scr_port = (int)l;
        } else if (key == "scr_realtime") {
            good = toLong(val, l) && (l == 0 || l == 1);
            scr_realtime = (int)l;
        } else if (key == "scr_tick_timeout") {
            good = toDouble(val, scr_tick_timeout) && scr_tick_timeout > 0;
        } else if (key == "scr_wait") {
            good = toDouble(val, scr_wait) && scr_wait >= 0;
        } else if (key == "host_lib") {
            host_lib = val;
        } else if (key == "host_module") {
            host_module = val;
        } else if (key == "host_index") {
            good = toLong(val, l) && l >= 0;
            host_index = (int)l;
        } else if (key == "log_csv") {
            log_csv = val;
        } else if (key == "summary") {
            summary = val;
        } else if (key == "track_angles") {
            std::istringstream in(val);
            int n = 0;
            double a;
            while (in >> a) {
                if (n < PNB_N_TRACK) track_angles[n] = a;
                n++;
            }
            good = n == PNB_N_TRACK && in.eof();
        } else if (key == "range") {
            good = toDouble(val, range) && range > 0;
        } else if (key == "offtrack_trackpos") {
            good = toDouble(val, offtrack_trackpos) && offtrack_trackpos > 0;
        } else if (key == "offtrack_ticks") {
            good = toLong(val, l) && l >= 1;
            offtrack_ticks = (int)l;
        } else if (key == "max_damage") {
            good = toDouble(val, max_damage);
        } else if (key == "stuck_seconds") {
            good = toDouble(val, stuck_seconds) && stuck_seconds >= 0;
        } else if (key == "max_distance") {
            good = toDouble(val, max_distance);
        } else if (key == "max_time") {
            good = toDouble(val, max_time);
        } else if (key == "steer_noise_std") {
            good = toDouble(val, steer_noise_std) && steer_noise_std >= 0;
        } else if (key == "steer_noise_tau") {
            good = toDouble(val, steer_noise_tau) && steer_noise_tau > 0;
        } else if (key == "seed") {
            good = toLong(val, l) && l >= 0;
            seed = (unsigned long)l;
        } else {
            error = "line " + std::to_string(lineno) + ": unknown key '" + key + "'";
            ok = false;
            break;
        }
        if (!good) {
            error = "line " + std::to_string(lineno) + ": bad value for '" + key + "': " + val;
            ok = false;
        }
    }
    fclose(f);
    if (ok && port == 0 && scr_port == 0 && host_lib.empty()) {
        error = "none of port (bridge), scr_port (SCR client) and host_lib (stock robot) is set: "
                "nothing drives";
        ok = false;
    }
    if (ok && port != 0 && scr_port != 0) {
        error = "port (binary bridge) and scr_port (SCR server) are both set: choose one";
        ok = false;
    }
    if (ok && !host_lib.empty() && host_module.empty()) {
        error = "host_lib is set but host_module (the entry symbol) is not";
        ok = false;
    }
    return ok;
}
