/*
 * pernnbot: scrserver.cpp -- the SCR text protocol over UDP (see scrserver.h).
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 */
#include "scrserver.h"

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <charconv>

namespace {

const int kMaxDatagram = 65536;

double monotonic() {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* Append the shortest decimal that reads back to the same double ("nan", "inf" as C). */
void appendNumber(std::string &out, double v) {
    char buf[32];
    auto r = std::to_chars(buf, buf + sizeof(buf), v);
    out.append(buf, r.ptr);
}

void appendGroup(std::string &out, const char *name, const double *v, int n) {
    out += '(';
    out += name;
    for (int i = 0; i < n; i++) {
        out += ' ';
        appendNumber(out, v[i]);
    }
    out += ')';
}

void appendInt(std::string &out, const char *name, double v) {
    out += '(';
    out += name;
    out += ' ';
    out += std::to_string((long)v);
    out += ')';
}

/* The numbers of group "(name ...)" in text: how many were read into out (up to max), -1 when
 * the group is absent, -2 when a token in it is not a finite number. */
int findGroup(const char *text, const char *name, double *out, int max) {
    const size_t len = strlen(name);
    for (const char *p = strchr(text, '('); p; p = strchr(p + 1, '(')) {
        if (strncmp(p + 1, name, len) != 0) continue;
        const char *q = p + 1 + len;
        if (*q != ' ' && *q != ')') continue; /* a longer name that starts the same */
        int n = 0;
        while (*q == ' ') q++;
        while (*q && *q != ')') {
            char *end = NULL;
            const double v = strtod(q, &end);
            if (end == q || !isfinite(v) || (*end != ' ' && *end != ')')) return -2;
            if (n < max) out[n] = v;
            n++;
            q = end;
            while (*q == ' ') q++;
        }
        if (*q != ')') return -2; /* unterminated */
        return n < max ? n : max;
    }
    return -1;
}

void note(std::string &list, const char *name) {
    if (!list.empty()) list += ' ';
    list += name;
}

}  // namespace

void parseScrAction(const char *text, ScrAction &act, ScrActionProblems &pr) {
    pr = ScrActionProblems();
    struct Field {
        const char *name;
        double lo, hi;
    };
    /* gear: -1 reverse .. 6, as SCR's car; focus: any angle, |f| > 90 means none */
    const Field fields[] = {{"accel", 0, 1},   {"brake", 0, 1}, {"clutch", 0, 1},
                            {"gear", -1, 6},   {"steer", -1, 1}, {"focus", -1e9, 1e9},
                            {"meta", 0, 2}};
    for (const Field &f : fields) {
        double v[5];
        const int n = findGroup(text, f.name, v, 5);
        if (n == -1) {
            note(pr.missing, f.name);
            continue;
        }
        if (n < 1) {
            note(pr.malformed, f.name);
            continue;
        }
        pr.any_field = true;
        double x = v[0];
        const bool auto_gear = strcmp(f.name, "gear") == 0 && x == GEAR_AUTO; /* pernn's */
        if (!auto_gear && (x < f.lo || x > f.hi)) {
            note(pr.clipped, f.name);
            x = x < f.lo ? f.lo : f.hi;
        }
        const std::string name(f.name);
        if (name == "accel") act.accel = x;
        else if (name == "brake") act.brake = x;
        else if (name == "clutch") act.clutch = x;
        else if (name == "steer") act.steer = x;
        else if (name == "gear") act.gear = (int)lround(x);
        else if (name == "focus") act.focus = x;
        else if (name == "meta") act.meta = (int)lround(x);
    }
}

std::string scrSensorMessage(const double *v, const double *focus, bool extras) {
    std::string s;
    s.reserve(2048);
    appendGroup(s, "angle", v + V_ANGLE, 1);
    appendGroup(s, "curLapTime", v + V_CUR_LAP_TIME, 1);
    appendGroup(s, "damage", v + V_DAMAGE, 1);
    appendGroup(s, "distFromStart", v + V_DIST_FROM_START, 1);
    appendGroup(s, "distRaced", v + V_DIST_RACED, 1);
    appendGroup(s, "focus", focus, 5);
    appendGroup(s, "fuel", v + V_FUEL, 1);
    appendInt(s, "gear", v[V_GEAR]);
    appendGroup(s, "lastLapTime", v + V_LAST_LAP_TIME, 1);
    appendGroup(s, "opponents", v + V_OPPONENTS, PNB_N_OPPONENTS);
    appendInt(s, "racePos", v[V_RACE_POS]);
    appendGroup(s, "rpm", v + V_RPM, 1);
    appendGroup(s, "speedX", v + V_SPEED_X, 1);
    appendGroup(s, "speedY", v + V_SPEED_Y, 1);
    appendGroup(s, "speedZ", v + V_SPEED_Z, 1);
    appendGroup(s, "track", v + V_TRACK, PNB_N_TRACK);
    appendGroup(s, "trackPos", v + V_TRACK_POS, 1);
    appendGroup(s, "wheelSpinVel", v + V_WHEEL_SPIN, PNB_N_WHEELS);
    appendGroup(s, "z", v + V_Z, 1);
    if (extras) appendGroup(s, "pernnExtras", v + V_ACCEL, PNB_N_VALUES - V_ACCEL);
    return s;
}

bool parseScrInit(const char *text, double *angles, bool &extras) {
    if (strncmp(text, "SCR", 3) != 0) return false;
    const char *init = strstr(text, "(init");
    if (!init || (init[5] != ' ' && init[5] != ')')) return false;
    double a[PNB_N_TRACK + 1];
    const int n = findGroup(init, "init", a, PNB_N_TRACK + 1);
    for (int i = 0; i < PNB_N_TRACK; i++) {
        angles[i] = n == PNB_N_TRACK ? a[i] : -90.0 + 10.0 * i;
    }
    double flag = 0.0;
    extras = findGroup(text, "pernn", &flag, 1) == 1 && flag == 1.0;
    return true;
}

bool ScrServer::open(int port, std::string &error) {
    close();
    fd_ = socket(AF_INET, SOCK_DGRAM, 0);
    if (fd_ < 0) {
        error = std::string("socket: ") + strerror(errno);
        return false;
    }
    struct sockaddr_in addr;
    memset(&addr, 0, sizeof(addr));
    addr.sin_family = AF_INET;
    addr.sin_port = htons((uint16_t)port);
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (bind(fd_, (struct sockaddr *)&addr, sizeof(addr)) < 0) {
        error = "cannot listen on 127.0.0.1:" + std::to_string(port) + ": " + strerror(errno);
        close();
        return false;
    }
    port_ = port;
    have_client_ = false;
    return true;
}

void ScrServer::send(const std::string &text) {
    if (fd_ < 0 || !have_client_) return;
    sendto(fd_, text.c_str(), text.size() + 1, 0, (struct sockaddr *)&client_, sizeof(client_));
}

static int readOne(int fd, double timeout_s, char *buf, struct sockaddr_in &from,
                   std::string &error) {
    const double deadline = timeout_s > 0 ? monotonic() + timeout_s : 0.0;
    for (;;) {
        int wait_ms = -1;
        if (timeout_s > 0) {
            const double left = deadline - monotonic();
            if (left <= 0) return 0;
            wait_ms = (int)(left * 1000.0) + 1;
        }
        struct pollfd pfd = {fd, POLLIN, 0};
        const int r = poll(&pfd, 1, wait_ms);
        if (r < 0) {
            if (errno == EINTR) continue;
            error = std::string("poll: ") + strerror(errno);
            return -1;
        }
        if (r == 0) continue; /* the deadline check above decides */
        socklen_t alen = sizeof(from);
        const ssize_t n = recvfrom(fd, buf, kMaxDatagram - 1, 0, (struct sockaddr *)&from, &alen);
        if (n < 0) {
            if (errno == EINTR || errno == EAGAIN) continue;
            error = std::string("recvfrom: ") + strerror(errno);
            return -1;
        }
        buf[n] = '\0'; /* a datagram may or may not carry its own NUL */
        return 1;
    }
}

bool ScrServer::waitForClient(double timeout_s, double *angles, bool &extras,
                              std::string &error) {
    static char buf[kMaxDatagram];
    const double deadline = timeout_s > 0 ? monotonic() + timeout_s : 0.0;
    for (;;) {
        double left = 0.0;
        if (timeout_s > 0) {
            left = deadline - monotonic();
            if (left <= 0) {
                error = "no SCR client identified on 127.0.0.1:" + std::to_string(port_) +
                        " within " + std::to_string((int)timeout_s) + " s";
                return false;
            }
        }
        struct sockaddr_in from;
        const int r = readOne(fd_, timeout_s > 0 ? left : 0.0, buf, from, error);
        if (r < 0) return false;
        if (r == 0) continue;
        if (!parseScrInit(buf, angles, extras)) {
            fprintf(stderr, "pernnbot: scr: ignored a datagram that is not SCR(init ...): %.60s\n",
                    buf);
            continue;
        }
        client_ = from;
        have_client_ = true;
        send("***identified***");
        return true;
    }
}

int ScrServer::receive(double timeout_s, std::string &text, std::string &error) {
    static char buf[kMaxDatagram];
    const double deadline = monotonic() + timeout_s;
    for (;;) {
        const double left = deadline - monotonic();
        if (left <= 0) return 0;
        struct sockaddr_in from;
        const int r = readOne(fd_, left, buf, from, error);
        if (r <= 0) return r;
        if (from.sin_addr.s_addr != client_.sin_addr.s_addr || from.sin_port != client_.sin_port) {
            foreign_datagrams++;
            continue;
        }
        double angles[PNB_N_TRACK];
        bool extras = false;
        if (parseScrInit(buf, angles, extras)) { /* a repeated init that crossed our reply */
            send("***identified***");
            continue;
        }
        text.assign(buf);
        return 1;
    }
}

void ScrServer::close() {
    if (fd_ >= 0) {
        ::close(fd_);
        fd_ = -1;
    }
    have_client_ = false;
}
