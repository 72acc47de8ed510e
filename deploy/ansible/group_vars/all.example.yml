# Copy to group_vars/all.yml and edit. Host or group values in the inventory win.

# What to install: a PyPI name, a wheel path on the host, or a VCS URL.
cornerfarm_package: cornerfarm
cornerfarm_upgrade: false
cornerfarm_venv: /opt/cornerfarm/venv

# The bus. With TLS, endpoints start with tls/ and the names must match the certificate.
coordinator_address: lab-server.example.org
coordinator_port: 7447
cornerfarm_tls: true
cornerfarm_tls_ca: files/ca.pem              # on the control machine
coordinator_tls_key: files/coordinator.key
coordinator_tls_cert: files/coordinator.pem
coordinator_endpoint: "{{ 'tls' if cornerfarm_tls | bool else 'tcp' }}/{{ coordinator_address }}:{{ coordinator_port }}"
lease_ms: 3000                               # a cut link is noticed after this long

# User/password of the bus (Zenoh usrpwd). Keep them in an ansible-vault file.
coordinator_user: coordinator
coordinator_password: change-me
worker_user: worker
worker_password: change-me
monitor_user: laptop
monitor_password: change-me

# The campaign the coordinator runs (on the control machine).
coordinator_campaign: files/campaign.yaml

# Workers.
worker_action: start                         # start | drain | stop
worker_instances: 2                          # systemd instances per host
worker_slots: auto                           # games per instance, or auto
worker_backend: rcss                         # rcss | synthetic
worker_rcssserver: /usr/local/bin/rcssserver
worker_helios_dir: /opt/helios-base          # CORNERFARM_HELIOS_DIR in the campaign
worker_formations_dir: /opt/cornerfarm/formations   # CORNERFARM_FORMATIONS
