# Merge the shards of job/hire-matrix and write the report to /results/paper/merged/report/.
# Apply after `kubectl wait --for=condition=complete job/hire-matrix`.
apiVersion: batch/v1
kind: Job
metadata:
  name: hire-merge
spec:
  backoffLimit: 1
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: registry.example.invalid/hire-bench:latest
          workingDir: /opt/hire
          command: ["bash", "deploy/merge.sh"]
          env:
            - name: HIRE_PROFILE
              value: paper
            - name: HIRE_OUT
              value: /results/paper
          resources:
            requests: {cpu: "1", memory: 2Gi}
          volumeMounts:
            - {name: results, mountPath: /results}
      volumes:
        - name: results
          persistentVolumeClaim: {claimName: hire-results}
