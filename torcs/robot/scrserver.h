/*
 * pernnbot: scrserver.h -- the SCR championship's text protocol over UDP (server side), so that
 * existing SCR clients (snakeoil, gym_torcs, course code) drive this robot's car unmodified.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 *
 * Written from the SCR manual (Loiacono et al., arXiv:1304.1672) and from reading how the
 * original scr_server behaves; no code of it is used. The exchange, on 127.0.0.1:<port>:
 *
 *   client -> server  "<id>(init a1 ... a19)"   id starts with "SCR"; the a_i are the client's
 *                                               19 range-finder angles in degrees (+ = right);
 *                                               without them the default fan -90:10:90.
 *                                               "(pernn 1)" anywhere in it asks for the extras.
 *   server -> client  "***identified***"
 *   each tick:
 *   server -> client  "(angle ..)(curLapTime ..)(damage ..)(distFromStart ..)(distRaced ..)
 *                      (focus f1..f5)(fuel ..)(gear ..)(lastLapTime ..)(opponents o1..o36)
 *                      (racePos ..)(rpm ..)(speedX ..)(speedY ..)(speedZ ..)(track t1..t19)
 *                      (trackPos ..)(wheelSpinVel w1..w4)(z ..)"   [+ "(pernnExtras e1..e15)"]
 *   client -> server  "(accel ..)(brake ..)(clutch ..)(gear ..)(steer ..)(focus ..)(meta ..)"
 *                     (gear 100 = let the robot shift, an extension for pernn's own policies;
 *                     meta 2 = stop the episode, ours too; fields a datagram lacks keep their
 *                     last value, where SCR resets them to its defaults)
 *   at the end        "***shutdown***" (race over) or "***restart***" (after meta 1)
 *
 * Every datagram the server sends ends with a NUL byte, as SCR's does (clients strip it).
 * Numbers are written in their shortest form that reads back to the same double, so a client
 * sees exactly the values the binary bridge carries.
 */
#ifndef PERNNBOT_SCRSERVER_H
#define PERNNBOT_SCRSERVER_H

#include <netinet/in.h>

#include <string>

#include "protocol.h"

/* One client action; the defaults are SCR's for fields a client never sends. */
struct ScrAction {
    double accel = 0.0, brake = 0.0, clutch = 0.0, steer = 0.0;
    int gear = 1;
    double focus = 0.0; /* degrees; outside [-90, 90] = no focus reading requested */
    int meta = 0;
};

/* What parseScrAction found wrong in one datagram (empty strings = nothing). */
struct ScrActionProblems {
    std::string missing;   /* fields the datagram did not carry: they keep their last value */
    std::string malformed; /* fields whose value did not parse or was not finite: kept too */
    std::string clipped;   /* fields out of range: clipped to it */
    bool any_field = false; /* at least one known field parsed */
};

/* Parse "(name v ...)(name v ...)" into act, which holds the last action on entry: fields
 * missing or malformed keep their value, out-of-range ones are clipped. */
void parseScrAction(const char *text, ScrAction &act, ScrActionProblems &problems);

/* The sensor message of one tick from the robot's value vector and the 5 focus readings;
 * extras appends the 15 values after the sensors, as the binary bridge has them: the logged
 * action columns (a hosted expert's action: the labels; NaN without one), then time, laps, x,
 * y, yaw and the action applied at the previous tick. */
std::string scrSensorMessage(const double *values, const double *focus, bool extras);

/* Parse the client's identification; false when text is not one. Fills the 19 angles (the
 * default fan when the client sends none or a wrong number) and whether it asked for extras. */
bool parseScrInit(const char *text, double *angles, bool &extras);

class ScrServer {
  public:
    ~ScrServer() { close(); }
    /* Bind 127.0.0.1:port (loopback only). */
    bool open(int port, std::string &error);
    /* Wait up to timeout_s (<= 0: for ever) for an identification; answer it. */
    bool waitForClient(double timeout_s, double *angles, bool &extras, std::string &error);
    /* Send a NUL-terminated text to the identified client. */
    void send(const std::string &text);
    /* Wait up to timeout_s for the client's next datagram: 1 = got one (in text), 0 = timed
     * out, -1 = socket error (in error). Datagrams from other addresses are dropped and
     * repeated identifications of the client are answered again. */
    int receive(double timeout_s, std::string &text, std::string &error);
    void close();
    bool isOpen() const { return fd_ >= 0; }
    int port() const { return port_; }
    long foreign_datagrams = 0; /* dropped: not from the identified client */

  private:
    int fd_ = -1;
    int port_ = 0;
    bool have_client_ = false;
    struct sockaddr_in client_;
};

#endif
