# Install cornerfarm on lab machines and run a farm: the coordinator on one host,
# workers (several systemd instances per host) on the others.
#
#   ansible-playbook -i inventory.ini playbook.yml                        install, start
#   ansible-playbook -i inventory.ini playbook.yml -e worker_action=drain finish games, stop
#   ansible-playbook -i inventory.ini playbook.yml -e worker_action=stop  stop at once
#   ansible-playbook -i inventory.ini playbook.yml --tags workers         workers only
#
# Settings: group_vars/all.example.yml (copy it to group_vars/all.yml and edit).

- name: Install cornerfarm into a virtual environment
  hosts: coordinator:workers
  become: true
  tags: [install]
  tasks:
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

    - name: cornerfarm is installed in {{ cornerfarm_venv }}
      ansible.builtin.pip:
        name: "{{ cornerfarm_package }}"
        virtualenv: "{{ cornerfarm_venv }}"
        virtualenv_command: python3 -m venv
        state: "{{ 'latest' if cornerfarm_upgrade | bool else 'present' }}"

    - name: The farm's CA certificate is installed
      ansible.builtin.copy:
        src: "{{ cornerfarm_tls_ca }}"
        dest: /etc/cornerfarm/ca.pem
        owner: root
        group: cornerfarm
        mode: "0640"
      when: cornerfarm_tls | bool

- name: Run the coordinator
  hosts: coordinator
  become: true
  tags: [coordinator]
  tasks:
    - name: The campaign file is in place
      ansible.builtin.copy:
        src: "{{ coordinator_campaign }}"
        dest: /etc/cornerfarm/campaign.yaml
        owner: root
        group: cornerfarm
        mode: "0640"
      notify: Restart the coordinator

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

    - name: The user/password dictionary lists every client
      ansible.builtin.template:
        src: templates/users.txt.j2
        dest: /etc/cornerfarm/users.txt
        owner: root
        group: cornerfarm
        mode: "0640"
      notify: Restart the coordinator

    - name: The coordinator's settings are written
      ansible.builtin.template:
        src: "templates/{{ item }}.j2"
        dest: "/etc/cornerfarm/{{ item }}"
        owner: root
        group: cornerfarm
        mode: "0640"
      loop: [coordinator.env, coordinator.json5]
      notify: Restart the coordinator

    - name: The coordinator's unit is installed
      ansible.builtin.copy:
        src: ../systemd/cornerfarm-coordinator.service
        dest: /etc/systemd/system/cornerfarm-coordinator.service
        mode: "0644"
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
    instances: "{{ range(1, (worker_instances | int) + 1) | list }}"
  tasks:
    - name: The action is one of start, drain, stop
      ansible.builtin.assert:
        that: worker_action in ["start", "drain", "stop"]
        fail_msg: "worker_action must be start, drain or stop, got {{ worker_action }}"

    - name: rcssserver is on this host
      ansible.builtin.command: "{{ worker_rcssserver }} --version"
      register: rcssserver_version
      changed_when: false
      failed_when: false
      when: worker_backend == "rcss" and worker_action == "start"

    - name: Refuse to start rcss workers without rcssserver
      ansible.builtin.assert:
        that: rcssserver_version.rc == 0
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

    - name: The worker unit template is installed
      ansible.builtin.copy:
        src: ../systemd/cornerfarm-worker@.service
        dest: /etc/systemd/system/cornerfarm-worker@.service
        mode: "0644"

    - name: Workers start
      ansible.builtin.systemd:
        name: "cornerfarm-worker@{{ item }}.service"
        state: started
        enabled: true
        daemon_reload: true
      loop: "{{ instances }}"
      when: worker_action == "start"

    - name: Workers drain (finish and deliver running games, then exit)
      ansible.builtin.systemd:
        name: "cornerfarm-worker@{{ item }}.service"
        state: stopped
        enabled: false
      loop: "{{ instances }}"
      when: worker_action == "drain"

    - name: Workers stop at once (their games are re-issued by the coordinator)
      ansible.builtin.command: "systemctl kill --signal=SIGKILL cornerfarm-worker@{{ item }}.service"
      loop: "{{ instances }}"
      changed_when: true
      failed_when: false
      when: worker_action == "stop"

    - name: Stopped workers stay stopped
      ansible.builtin.systemd:
        name: "cornerfarm-worker@{{ item }}.service"
        state: stopped
        enabled: false
      loop: "{{ instances }}"
      when: worker_action == "stop"
