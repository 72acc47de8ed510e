# Copy to group_vars/all.yml and edit. Host or group values in the inventory win.

# What to install. cornerfarm is in no public index: build a wheel from a checkout
# (`python3 -m pip wheel --no-deps -w deploy/ansible/files .`) and name it here; it is
# copied to every host and installed with its dependencies. Or leave it empty and give
# cornerfarm_package: a VCS URL (git+https://...) or a name on your lab's own index.
cornerfarm_wheel: files/cornerfarm-0.1.0-py3-none-any.whl   # on the control machine
cornerfarm_package: ""
cornerfarm_upgrade: false                    # true: install again (a new wheel), restart

# The bus. With TLS, endpoints start with tls/ and the names must match the certificate.
coordinator_address: lab-server                # a name in its certificate (subjectAltName)
coordinator_port: 7447
cornerfarm_tls: true
cornerfarm_tls_ca: files/ca.pem              # on the control machine
coordinator_tls_key: files/coordinator.key
coordinator_tls_cert: files/coordinator.pem
coordinator_endpoint: "{{ 'tls' if cornerfarm_tls | bool else 'tcp' }}/{{ coordinator_address }}:{{ coordinator_port }}"
lease_ms: 3000                               # a cut link is noticed after this long

# Who may use the bus (Zenoh user/password), each with its role: worker, monitor
# (progress, table, dashboards: read only), selector (Selector queries only), or
# coordinator (only for a coordinator that joins another router). `cornerfarm acl` turns
# it into the coordinator's access control and users file. Keep the passwords in an
# ansible-vault file.
bus_prefix: cornerfarm                       # the campaign's bus.prefix
bus_users:
  worker: {role: worker, password: change-me}     # the workers' shared user
  laptop: {role: monitor, password: change-me}
  team: {role: selector, password: change-me}
worker_user: worker                          # which of bus_users the workers log in as
# true: each worker host logs in as a user of its own, named after the host (its
# workers' ids are HOST-N), so that one host can be shut out alone and none can speak
# for another; give each host its worker_password (host_vars, ansible-vault).
worker_host_users: false
worker_password: change-me                   # with worker_host_users: this host's own

# The campaign the coordinator runs (on the control machine), and the files it names
# beside it (clusters_from, bus.zenoh_config, ...); all are copied to /etc/cornerfarm/
# on the coordinator and on every worker (which checks at start that it can play every
# game of the campaign, and plays only its games).
coordinator_campaign: files/campaign.yaml
campaign_files: []                           # e.g. [files/clusters.yaml]

# Workers.
worker_action: start                         # start | drain | stop
worker_check_campaign: true                  # --campaign: check the host can play every
                                             # game, play only this campaign's (the
                                             # campaign and campaign_files are copied)
worker_instances: 1                          # systemd instances per host
worker_slots: auto                           # games per instance, or auto (measured from
                                             # the whole host's cores: with several
                                             # instances give a number instead)
worker_backend: rcss                         # rcss | synthetic
worker_rcssserver: /usr/local/bin/rcssserver
worker_helios_dir: /opt/helios-base/build/bin   # CORNERFARM_HELIOS_DIR: sample_player, player.conf
worker_formations_dir: /opt/cornerfarm/formations   # CORNERFARM_FORMATIONS: your own formations, if the campaign names them
worker_opponents_dir: /opt/cornerfarm/defences      # CORNERFARM_OPPONENTS: the opponents'
worker_env: {}                               # more variables the campaign names: {NAME: value}
