# Install cornerfarm on lab machines and run a farm: the coordinator on one host,
# workers (one or more systemd instances per host) on the others.
#
#   ansible-playbook -i inventory.ini playbook.yml                        install, start
#   ansible-playbook -i inventory.ini playbook.yml -e worker_action=drain finish games, stop
#   ansible-playbook -i inventory.ini playbook.yml -e worker_action=stop  stop at once
#   ansible-playbook -i inventory.ini playbook.yml --tags workers         workers only
#
# Settings: group_vars/all.example.yml (copy it to group_vars/all.yml and edit).
# Run it again (without --tags) after a change: a new wheel (with cornerfarm_upgrade), a
# campaign or a setting restarts what it concerns; a worker's restart drains it first.
# Logs: journalctl -u cornerfarm-coordinator, journalctl -u 'cornerfarm-worker@*'.

- name: Install cornerfarm into a virtual environment
  hosts: coordinator:workers
  become: true
  tags: [install]
  vars:
    venv: /opt/cornerfarm/venv                 # the units run /opt/cornerfarm/venv/bin/cornerfarm
    wheel: "{{ cornerfarm_wheel | default('') }}"
  tasks:
    - name: A wheel or a package is named
      ansible.builtin.assert:
        that: wheel != '' or cornerfarm_package | default('') != ''
        fail_msg: >-
          set cornerfarm_wheel (built with `python3 -m pip wheel --no-deps -w files .` in a
          checkout) or cornerfarm_package (a VCS URL, or a name on your lab's own index)

    - name: Python's venv module is there (Debian and Ubuntu)
      ansible.builtin.apt:
        name: [python3-venv, python3-pip]
        state: present
        update_cache: true
        cache_valid_time: 86400
      when: ansible_facts["os_family"] == "Debian"

    - name: The cornerfarm system user exists
      ansible.builtin.user:
        name: cornerfarm
        system: true
        shell: /usr/sbin/nologin
        home: /var/lib/cornerfarm
        create_home: true

    - name: The settings directory exists
      ansible.builtin.file:
        path: /etc/cornerfarm
        state: directory
        owner: root
        group: cornerfarm
        mode: "0750"

    - name: The wheel is on the host
      ansible.builtin.copy:
        src: "{{ wheel }}"
        dest: "/var/lib/cornerfarm/{{ wheel | basename }}"
        mode: "0644"
      when: wheel != ''

    - name: cornerfarm is installed in {{ venv }}
      ansible.builtin.pip:
        name: "{{ ('/var/lib/cornerfarm/' ~ (wheel | basename)) if wheel != '' else cornerfarm_package }}"
        virtualenv: "{{ venv }}"
        virtualenv_command: python3 -m venv
        state: "{{ 'forcereinstall' if cornerfarm_upgrade | bool else 'present' }}"
      register: installed

    - name: The farm's CA certificate is installed
      ansible.builtin.copy:
        src: "{{ cornerfarm_tls_ca }}"
        dest: /etc/cornerfarm/ca.pem
        owner: root
        group: cornerfarm
        mode: "0640"
      when: cornerfarm_tls | bool

    - name: The campaign is in place (the coordinator runs it, the workers check it)
      ansible.builtin.copy:
        src: "{{ coordinator_campaign }}"
        dest: /etc/cornerfarm/campaign.yaml
        owner: root
        group: cornerfarm
        mode: "0640"
      register: campaign_copied

    - name: The files the campaign names are beside it (clusters_from, ...)
      ansible.builtin.copy:
        src: "{{ item }}"
        dest: "/etc/cornerfarm/{{ item | basename }}"
        owner: root
        group: cornerfarm
        mode: "0640"
      loop: "{{ campaign_files }}"
      register: files_copied

    - name: Remember whether cornerfarm or its campaign changed here
      ansible.builtin.set_fact:
        cornerfarm_changed: "{{ installed.changed or campaign_copied.changed or files_copied.changed }}"

- name: Run the coordinator
  hosts: coordinator
  become: true
  tags: [coordinator]
  tasks:
    - name: The coordinator's key and certificate are in place
      ansible.builtin.copy:
        src: "{{ item.src }}"
        dest: "{{ item.dest }}"
        owner: root
        group: cornerfarm
        mode: "0640"
      loop:
        - {src: "{{ coordinator_tls_key }}", dest: /etc/cornerfarm/coordinator.key}
        - {src: "{{ coordinator_tls_cert }}", dest: /etc/cornerfarm/coordinator.pem}
      when: cornerfarm_tls | bool
      notify: Restart the coordinator

    - name: The bus roster lists every user and its role
      ansible.builtin.template:
        src: templates/roster.yaml.j2
        dest: /etc/cornerfarm/roster.yaml
        owner: root
        group: root
        mode: "0600"
      register: roster

    - name: Was the access control written already
      ansible.builtin.stat:
        path: /etc/cornerfarm/coordinator.json5
      register: access

    # The same command as by hand (docs/deployment.md): the access control and the
    # users file come from the roster, never from a copy of its rules.
    - name: cornerfarm acl writes the coordinator's Zenoh settings and users file
      ansible.builtin.command: >-
        /opt/cornerfarm/venv/bin/cornerfarm acl /etc/cornerfarm/roster.yaml
        --config /etc/cornerfarm/coordinator.json5 --users /etc/cornerfarm/users.txt
        --lease-ms {{ lease_ms }}
        {% if cornerfarm_tls | bool %}--tls-key /etc/cornerfarm/coordinator.key
        --tls-cert /etc/cornerfarm/coordinator.pem{% endif %}
      when: roster.changed or not access.stat.exists or installed.changed | default(false)
      notify: Restart the coordinator

    - name: The coordinator (user cornerfarm) can read them
      ansible.builtin.file:
        path: "/etc/cornerfarm/{{ item }}"
        owner: root
        group: cornerfarm
        mode: "0640"
      loop: [coordinator.json5, users.txt]

    - name: The coordinator's settings are written
      ansible.builtin.template:
        src: templates/coordinator.env.j2
        dest: /etc/cornerfarm/coordinator.env
        owner: root
        group: cornerfarm
        mode: "0640"
      notify: Restart the coordinator

    - name: The coordinator's unit is installed
      ansible.builtin.copy:
        src: ../systemd/cornerfarm-coordinator.service
        dest: /etc/systemd/system/cornerfarm-coordinator.service
        mode: "0644"
      notify: Restart the coordinator

    - name: A new cornerfarm or campaign restarts the coordinator (it resumes its database)
      ansible.builtin.debug:
        msg: cornerfarm or the campaign changed on {{ inventory_hostname }}
      changed_when: true
      when: cornerfarm_changed | default(false) | bool
      notify: Restart the coordinator

    - name: The coordinator runs
      ansible.builtin.systemd:
        name: cornerfarm-coordinator.service
        state: started
        enabled: true
        daemon_reload: true

  handlers:
    - name: Restart the coordinator
      ansible.builtin.systemd:
        name: cornerfarm-coordinator.service
        state: restarted
        daemon_reload: true

- name: Run the workers
  hosts: workers
  become: true
  tags: [workers]
  vars:
    units: >-
      {{ range(1, (worker_instances | int) + 1) | map('string')
         | map('regex_replace', '^', 'cornerfarm-worker@') | map('regex_replace', '$', '.service')
         | join(' ') }}
  tasks:
    - name: The action is one of start, drain, stop
      ansible.builtin.assert:
        that: worker_action in ["start", "drain", "stop"]
        fail_msg: "worker_action must be start, drain or stop, got {{ worker_action }}"

    # rcssserver prints its version and exits 1; the worker's own check reads that line.
    # With no home it writes no configuration files.
    - name: rcssserver is on this host
      ansible.builtin.command: "{{ worker_rcssserver }} --version"
      environment:
        HOME: /nonexistent
      register: rcssserver_version
      changed_when: false
      failed_when: false
      when: worker_backend == "rcss" and worker_action == "start"

    - name: Refuse to start rcss workers without rcssserver
      ansible.builtin.assert:
        that: "'rcssserver-' in rcssserver_version.stdout | default('')"
        fail_msg: >-
          {{ worker_rcssserver }} is not runnable on {{ inventory_hostname }}
          ({{ rcssserver_version.msg | default(rcssserver_version.stderr | default('')) }});
          install rcssserver or set worker_rcssserver
      when: worker_backend == "rcss" and worker_action == "start"

    - name: The worker's settings are written
      ansible.builtin.template:
        src: "templates/{{ item }}.j2"
        dest: "/etc/cornerfarm/{{ item }}"
        owner: root
        group: cornerfarm
        mode: "0640"
      loop: [worker.env, worker.json5]
      register: settings_written

    - name: The worker unit template is installed
      ansible.builtin.copy:
        src: ../systemd/cornerfarm-worker@.service
        dest: /etc/systemd/system/cornerfarm-worker@.service
        mode: "0644"
      register: unit_installed

    - name: Workers start
      ansible.builtin.systemd:
        name: "{{ item }}"
        state: started
        enabled: true
        daemon_reload: true
      loop: "{{ units.split() }}"
      when: worker_action == "start"

    - name: Workers restart on a new cornerfarm, campaign or setting (each drains first, all at once)
      ansible.builtin.command: "systemctl restart {{ units }}"
      changed_when: true
      when: >-
        worker_action == "start" and (settings_written.changed or unit_installed.changed
        or cornerfarm_changed | default(false) | bool)

    - name: Workers drain, all at once (finish and deliver running games, then exit)
      ansible.builtin.command: "systemctl disable --now {{ units }}"
      changed_when: true
      when: worker_action == "drain"

    # A pending stop keeps systemd from restarting a unit that SIGKILL ends.
    - name: Workers stop at once (their games are re-issued by the coordinator)
      ansible.builtin.shell: >-
        systemctl disable {{ units }};
        systemctl stop --no-block {{ units }};
        systemctl kill --signal=SIGKILL {{ units }}
      changed_when: true
      failed_when: false
      when: worker_action == "stop"
