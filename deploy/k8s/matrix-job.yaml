# The hire-bench matrix as a Kubernetes Indexed Job: pod i runs shard i of `completions`.
# Build and push the image (deploy/Dockerfile), set `image`, then:
#   kubectl apply -f deploy/k8s/matrix-job.yaml
#   kubectl wait --for=condition=complete job/hire-matrix --timeout=48h
#   kubectl apply -f deploy/k8s/merge-job.yaml
# A pod that fails is retried per index (backoffLimitPerIndex); the retry resumes its shard.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: hire-results
spec:
  accessModes: ["ReadWriteMany"]   # every shard pod and the merge pod mount it
  resources:
    requests:
      storage: 20Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: hire-matrix
spec:
  completionMode: Indexed
  completions: 16                  # number of shards: keep HIRE_SHARD_COUNT equal
  parallelism: 16
  backoffLimitPerIndex: 3
  maxFailedIndexes: 4
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: registry.example.invalid/hire-bench:latest
          workingDir: /opt/hire
          command: ["bash", "deploy/shard.sh"]   # reads JOB_COMPLETION_INDEX, set by the Job
          env:
            - name: HIRE_SHARD_COUNT
              value: "16"
            - name: HIRE_PROFILE
              value: paper
            - name: HIRE_OUT
              value: /results/paper
            - name: HIRE_JOBS
              value: "8"
          resources:
            requests: {cpu: "8", memory: 16Gi}
            limits: {cpu: "8", memory: 16Gi}
          volumeMounts:
            - {name: results, mountPath: /results}
      volumes:
        - name: results
          persistentVolumeClaim: {claimName: hire-results}
