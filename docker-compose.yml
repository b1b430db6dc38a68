# A Zenoh router and the four footstep services, each in its own container, all from one image.
#   docker compose up -d                    # router + terrain, planner, step_control, params
#   docker compose --profile demo up -d     # ... plus a simulated lidar on the "mixed" course
#   .venv/bin/footstep plan --connect tcp/127.0.0.1:7447 --goal 5.0 0 0
# Services are configured only by the flags every footstep command shares (--mode, --connect,
# --namespace, --rerun) plus where each keeps its state on the `state` volume; see
# docs/operator_guide.md. For a second robot, copy the four services with another --namespace
# (e.g. atlas/footstep) against the same router.
#
# Secured (profile "secure": mutual TLS, access control by certificate; see docs/security.md):
#   docker compose --profile secure up -d router-secure params-secure terrain-secure planner-secure step_control-secure
# The one-shot secure-init fills the `certs` volume once (a CA, a certificate and a Zenoh config per identity);
# clients on the host take theirs from it (docs/security.md, "Compose").
name: footstep

x-service: &service
  build: .
  image: footstep:latest
  init: true
  restart: unless-stopped
  stop_grace_period: 10s
  depends_on:
    router:
      condition: service_started

services:
  router:
    # The official Zenoh router; keep its version in step with eclipse-zenoh in pyproject.toml.
    image: eclipse/zenoh:1.10.2
    init: true
    restart: unless-stopped
    command: ["-c", "/etc/zenoh/router.json5", "--no-multicast-scouting"]
    volumes:
      - ./config/zenoh/router.json5:/etc/zenoh/router.json5:ro
    ports:
      # Host tools (footstep plan, footstep params, Rerun-side clients) reach it on loopback only.
      - "127.0.0.1:7447:7447"

  terrain:
    <<: *service
    command: ["service", "terrain", "--mode", "client", "--connect", "tcp/router:7447",
              "--namespace", "footstep", "--map-file", "/var/lib/footstep/terrain/footstep.npz"]
    volumes:
      - state:/var/lib/footstep

  planner:
    <<: *service
    command: ["service", "planner", "--mode", "client", "--connect", "tcp/router:7447",
              "--namespace", "footstep"]

  step_control:
    <<: *service
    command: ["service", "step_control", "--mode", "client", "--connect", "tcp/router:7447",
              "--namespace", "footstep", "--journal", "/var/lib/footstep/step_control/footstep.journal"]
    volumes:
      - state:/var/lib/footstep

  params:
    <<: *service
    command: ["service", "params", "--mode", "client", "--connect", "tcp/router:7447",
              "--namespace", "footstep", "--state-dir", "/var/lib/footstep/params"]
    volumes:
      - state:/var/lib/footstep

  sim-sensor:
    <<: *service
    profiles: ["demo"]
    command: ["sim-sensor", "--scenario", "mixed", "--rate", "5", "--mode", "client",
              "--connect", "tcp/router:7447", "--namespace", "footstep"]

  # ---------------------------------------------------------------- profile "secure"
  secure-init:
    <<: *service
    profiles: ["secure"]
    restart: "no"
    depends_on: {}
    command: ["secure", "init", "/certs", "--skip-existing", "--hosts", "router-secure",
              "--listen", "tls/[::]:7447", "--connect", "tls/router-secure:7447"]
    volumes:
      - certs:/certs

  router-secure:
    image: eclipse/zenoh:1.10.2
    profiles: ["secure"]
    init: true
    restart: unless-stopped
    command: ["-c", "/certs/router.json5", "--no-multicast-scouting"]
    depends_on:
      secure-init:
        condition: service_completed_successfully
    volumes:
      - certs:/certs:ro
    ports:
      # TLS only, and only certificates of the CA in `certs` get in; widen to "7448:7447" to serve other machines.
      - "127.0.0.1:7448:7447"

  terrain-secure:
    <<: *service
    profiles: ["secure"]
    depends_on: {router-secure: {condition: service_started}}
    volumes: ["certs:/certs:ro", "secure-state:/var/lib/footstep"]
    command: ["service", "terrain", "--zenoh-config", "/certs/terrain.json5", "--namespace", "footstep",
              "--map-file", "/var/lib/footstep/terrain/footstep.npz"]

  planner-secure:
    <<: *service
    profiles: ["secure"]
    depends_on: {router-secure: {condition: service_started}}
    volumes: ["certs:/certs:ro", "secure-state:/var/lib/footstep"]
    command: ["service", "planner", "--zenoh-config", "/certs/planner.json5", "--namespace", "footstep"]

  step_control-secure:
    <<: *service
    profiles: ["secure"]
    depends_on: {router-secure: {condition: service_started}}
    volumes: ["certs:/certs:ro", "secure-state:/var/lib/footstep"]
    command: ["service", "step_control", "--zenoh-config", "/certs/step_control.json5", "--namespace", "footstep",
              "--journal", "/var/lib/footstep/step_control/footstep.journal"]

  params-secure:
    <<: *service
    profiles: ["secure"]
    depends_on: {router-secure: {condition: service_started}}
    volumes: ["certs:/certs:ro", "secure-state:/var/lib/footstep"]
    command: ["service", "params", "--zenoh-config", "/certs/params.json5", "--namespace", "footstep",
              "--state-dir", "/var/lib/footstep/params"]

volumes:
  # Certificates, keys and per-identity Zenoh configs of the secure profile (written once by secure-init).
  certs: {}
  secure-state: {}
  # Parameter-set updates and active sets (params), the step journal (step_control) and terrain state
  # survive container restarts and image upgrades.
  state: {}
